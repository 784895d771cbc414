"""``slam serve``: registered by ``server.cli``."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    """Add ``serve`` to the ``slam`` app."""
