"""Opening the index: the embedded SQLite file, or a shared Postgres (SQLAlchemy 2 + psycopg 3).

SQLite keeps the first index's settings: one connection shared under a lock, WAL journal,
``synchronous=FULL`` (a committed row survives power loss) and a 5 s busy timeout. Its tables
come from ``metadata.create_all``, which, like the first index's ``CREATE TABLE IF NOT EXISTS``,
also opens a file written before SQLAlchemy (it has no Alembic version to start from).

Postgres gets its tables from the Alembic migrations, ``upgrade head`` at every start, under an
advisory lock so that servers starting together migrate once.
"""

from __future__ import annotations

from pathlib import Path

import sqlalchemy as sa
from alembic import command
from alembic.config import Config
from sqlalchemy.engine import URL, Engine, make_url
from sqlalchemy.pool import StaticPool

from server.storage.schema import metadata

MIGRATIONS = Path(__file__).resolve().parent / "migrations"
MIGRATION_LOCK_KEY = 0x534C414D  # "SLAM": the pg_advisory_lock key servers migrate under
SQLITE_PRAGMAS = ("PRAGMA journal_mode=WAL", "PRAGMA synchronous=FULL", "PRAGMA busy_timeout=5000")


def sqlite_url(path: Path) -> str:
    """The SQLAlchemy URL of the SQLite file ``path``."""
    return URL.create("sqlite", database=str(Path(path))).render_as_string()


def normalize_url(url: str) -> URL:
    """Parse a database URL; ``postgresql://`` means psycopg 3 (SQLAlchemy's default is psycopg2).

    Raises ``ValueError`` for anything but a ``sqlite`` or ``postgresql`` URL.
    """
    parsed = make_url(url)
    backend = parsed.get_backend_name()
    if backend not in ("sqlite", "postgresql"):
        raise ValueError(f"database URL must be postgresql://... or sqlite://..., not {backend}")
    if backend == "postgresql" and parsed.drivername in ("postgresql", "postgres"):
        parsed = parsed.set(drivername="postgresql+psycopg")
    return parsed


def open_engine(url: str) -> Engine:
    """An engine on ``url`` whose tables exist at the current schema (see the module docstring)."""
    parsed = normalize_url(url)
    if parsed.get_backend_name() == "sqlite":
        return _open_sqlite(parsed)
    engine = sa.create_engine(parsed, pool_pre_ping=True, pool_size=4, max_overflow=4)
    upgrade(engine)
    return engine


def _open_sqlite(url: URL) -> Engine:
    if url.database and url.database != ":memory:":
        Path(url.database).parent.mkdir(parents=True, exist_ok=True)
    # One connection for all threads (the Store serializes calls), as the first index had; the
    # driver's own transaction handling is off so that ``engine.begin()`` issues BEGIN itself.
    engine = sa.create_engine(
        url,
        poolclass=StaticPool,
        connect_args={"check_same_thread": False},
    )

    @sa.event.listens_for(engine, "connect")
    def _configure(dbapi_connection, _record) -> None:
        dbapi_connection.isolation_level = None
        for pragma in SQLITE_PRAGMAS:
            dbapi_connection.execute(pragma)

    @sa.event.listens_for(engine, "begin")
    def _begin(connection) -> None:
        connection.exec_driver_sql("BEGIN")

    metadata.create_all(engine)
    return engine


def alembic_config(connection: sa.Connection | None = None) -> Config:
    """Alembic's configuration for our migrations, run on ``connection`` when given."""
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS))
    config.attributes["connection"] = connection
    return config


def upgrade(engine: Engine, revision: str = "head") -> None:
    """Run the migrations up to ``revision`` (Postgres: under the advisory lock)."""
    with engine.begin() as connection:
        if engine.dialect.name == "postgresql":
            connection.execute(sa.select(sa.func.pg_advisory_xact_lock(MIGRATION_LOCK_KEY)))
        command.upgrade(alembic_config(connection), revision)
