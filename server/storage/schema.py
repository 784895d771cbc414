"""The index's tables (SQLAlchemy Core): the one description both SQLite and Postgres use.

Records are JSON text, as they were in the first SQLite index, so an ``index.sqlite`` written
before SQLAlchemy opens unchanged. Key columns compare byte-wise on both databases (SQLite's
``BINARY``, Postgres' ``C`` collation): a name is unique, and lists sort, the same way on both.

The Alembic migrations (:mod:`server.storage.migrations`) must create exactly these tables;
``tests/test_store.py`` checks that they do.
"""

from __future__ import annotations

import sqlalchemy as sa

KEY = sa.Text().with_variant(sa.Text(collation="C"), "postgresql")
"""A text key that compares byte-wise on both databases (see the module docstring)."""

metadata = sa.MetaData()

maps = sa.Table(
    "maps",
    metadata,
    sa.Column("id", KEY, primary_key=True),
    sa.Column("name", KEY, nullable=False, unique=True),
    sa.Column("created_at", sa.Float, nullable=False),
    sa.Column("meta", sa.Text, nullable=False),
)

jobs = sa.Table(
    "jobs",
    metadata,
    sa.Column("id", KEY, primary_key=True),
    sa.Column("created_at", sa.Float, nullable=False),
    sa.Column("status", sa.Text, nullable=False),
    sa.Column("record", sa.Text, nullable=False),
)

orders = sa.Table(
    "orders",
    metadata,
    sa.Column("id", KEY, primary_key=True),
    sa.Column("created_at", sa.Float, nullable=False),
    sa.Column("record", sa.Text, nullable=False),
)

places = sa.Table(
    "places",
    metadata,
    sa.Column("map_id", KEY, primary_key=True),
    sa.Column("name", KEY, primary_key=True),
    sa.Column("record", sa.Text, nullable=False),
)

zones = sa.Table(
    "zones",
    metadata,
    sa.Column("id", KEY, primary_key=True),
    sa.Column("map_id", KEY, nullable=False),
    sa.Column("record", sa.Text, nullable=False),
)

vda_orders = sa.Table(
    "vda_orders",
    metadata,
    sa.Column("order_id", KEY, primary_key=True),
    sa.Column("created_at", sa.Float, nullable=False),
    sa.Column("record", sa.Text, nullable=False),
)

fleet_robots = sa.Table(
    "fleet_robots",
    metadata,
    sa.Column("robot_id", KEY, primary_key=True),
    sa.Column("record", sa.Text, nullable=False),
)

sessions = sa.Table(
    "sessions",
    metadata,
    sa.Column("id", KEY, primary_key=True),
    sa.Column("created_at", sa.Float, nullable=False),
    sa.Column("record", sa.Text, nullable=False),
)

robot_owners = sa.Table(
    "robot_owners",
    metadata,
    sa.Column("robot_id", KEY, primary_key=True),
    sa.Column("server_id", KEY, nullable=False),
    sa.Column("claimed_at", sa.Float, nullable=False),
    sa.Column("lease_until", sa.Float, nullable=False),
)
"""Which API server hosts which robot's live sessions, until ``lease_until`` (epoch s)."""
