"""Alembic environment: runs on the connection that :func:`server.storage.database.upgrade`
passes in ``config.attributes["connection"]``, or else on the ``sqlalchemy.url`` option (for
``alembic revision --autogenerate`` with a config file naming this folder and a database).
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import context

from server.storage.schema import metadata

config = context.config
connection = config.attributes.get("connection")


def _run(on: sa.Connection) -> None:
    context.configure(connection=on, target_metadata=metadata, compare_type=True)
    with context.begin_transaction():
        context.run_migrations()


if connection is not None:
    _run(connection)
else:
    engine = sa.create_engine(config.get_main_option("sqlalchemy.url"))
    with engine.begin() as fresh:
        _run(fresh)
