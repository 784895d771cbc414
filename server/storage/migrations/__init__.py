"""Alembic migrations of the index (``upgrade head`` runs at startup on Postgres)."""
