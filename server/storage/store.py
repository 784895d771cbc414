"""The index of saved maps (with their places and keep-out zones), replay jobs, delivery orders
(the first kind and VDA 5050 orders), stored sessions and robot ownership.

One interface over two databases (SQLAlchemy 2 Core): the embedded SQLite file (the default,
WAL mode) or a Postgres that several API servers share (:mod:`server.storage.database`).
The files themselves live in the data folder and are written atomically
(:mod:`server.storage.files`); the index only points at them, so a restart finds every map and job
that was committed.
"""

from __future__ import annotations

import contextlib
import json
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import sqlalchemy as sa
from sqlalchemy.dialects import postgresql, sqlite

from server.storage import schema as t
from server.storage.database import open_engine, sqlite_url


class Store:
    """Thread-safe index; every call is one short transaction.

    ``target`` is a database URL (``postgresql://...``, ``sqlite:///...``) or the path of a
    SQLite file.
    """

    def __init__(self, target: str | Path) -> None:
        url = target if isinstance(target, str) and "://" in target else sqlite_url(target)
        self.engine = open_engine(url)
        self.dialect = self.engine.dialect.name
        # SQLite runs on one shared connection: calls take turns, as they did before.
        self._lock = threading.Lock() if self.dialect == "sqlite" else contextlib.nullcontext()

    @property
    def shared(self) -> bool:
        """Whether other servers may use this index too (Postgres), or only this one (SQLite)."""
        return self.dialect != "sqlite"

    def close(self) -> None:
        with self._lock:
            self.engine.dispose()

    @contextlib.contextmanager
    def transaction(self) -> Iterator[sa.Connection]:
        """One transaction (committed on success, rolled back on an exception)."""
        with self._lock, self.engine.begin() as connection:
            yield connection

    def journal_mode(self) -> str:
        """SQLite's journal mode (``wal``); ``postgres`` for Postgres."""
        if self.dialect != "sqlite":
            return "postgres"
        with self.transaction() as db:
            return str(db.exec_driver_sql("PRAGMA journal_mode").scalar())

    def _upsert(self, table: sa.Table, **values: Any) -> None:
        """Insert a row, or replace the one with its primary key (SQLite's INSERT OR REPLACE)."""
        insert = (postgresql if self.dialect == "postgresql" else sqlite).insert(table)
        keys = [column.name for column in table.primary_key.columns]
        changes = {name: value for name, value in values.items() if name not in keys}
        statement = insert.values(**values).on_conflict_do_update(index_elements=keys, set_=changes)
        with self.transaction() as db:
            db.execute(statement)

    def _records(self, statement: sa.Select) -> list[dict[str, Any]]:
        with self.transaction() as db:
            return [json.loads(text) for text in db.execute(statement).scalars()]

    def _record(self, statement: sa.Select) -> dict[str, Any] | None:
        with self.transaction() as db:
            text = db.execute(statement).scalar()
        return None if text is None else json.loads(text)

    def _delete(self, statement: sa.Delete) -> bool:
        with self.transaction() as db:
            return db.execute(statement).rowcount > 0

    # --- maps ---------------------------------------------------------------------------

    def insert_map(self, map_id: str, name: str, meta: dict[str, Any]) -> bool:
        """Index a new map; ``False`` (and nothing written) when its id or name is taken.

        Never replaces a row: an acknowledged map keeps its name.
        """
        created_at = float(meta.get("created_at", time.time()))
        row = {"id": map_id, "name": name, "created_at": created_at, "meta": json.dumps(meta)}
        try:
            with self.transaction() as db:
                db.execute(sa.insert(t.maps).values(**row))
        except sa.exc.IntegrityError:
            return False
        return True

    def get_map(self, map_id: str) -> dict[str, Any] | None:
        return self._record(sa.select(t.maps.c.meta).where(t.maps.c.id == map_id))

    def map_name_taken(self, name: str) -> bool:
        with self.transaction() as db:
            found = db.execute(sa.select(t.maps.c.id).where(t.maps.c.name == name)).first()
        return found is not None

    def list_maps(self) -> list[dict[str, Any]]:
        newest = (t.maps.c.created_at.desc(), t.maps.c.id)
        return self._records(sa.select(t.maps.c.meta).order_by(*newest))

    def delete_map(self, map_id: str) -> bool:
        return self._delete(sa.delete(t.maps).where(t.maps.c.id == map_id))

    # --- jobs ---------------------------------------------------------------------------

    def put_job(self, record: dict[str, Any]) -> None:
        self._upsert(t.jobs, id=record["id"], created_at=record["created_at"],
                     status=record["status"], record=json.dumps(record))  # fmt: skip

    def get_job(self, job_id: str) -> dict[str, Any] | None:
        return self._record(sa.select(t.jobs.c.record).where(t.jobs.c.id == job_id))

    def list_jobs(self) -> list[dict[str, Any]]:
        newest = (t.jobs.c.created_at.desc(), t.jobs.c.id)
        return self._records(sa.select(t.jobs.c.record).order_by(*newest))

    # --- delivery orders ----------------------------------------------------------------

    def put_order(self, record: dict[str, Any]) -> None:
        self._upsert(t.orders, id=record["id"], created_at=record["created_at"],
                     record=json.dumps(record))  # fmt: skip

    def list_orders(self) -> list[dict[str, Any]]:
        oldest = (t.orders.c.created_at, t.orders.c.id)
        return self._records(sa.select(t.orders.c.record).order_by(*oldest))

    # --- places and keep-out zones of saved maps -----------------------------------------

    def put_place(self, map_id: str, record: dict[str, Any]) -> None:
        self._upsert(t.places, map_id=map_id, name=record["name"], record=json.dumps(record))

    def delete_place(self, map_id: str, name: str) -> bool:
        where = (t.places.c.map_id == map_id) & (t.places.c.name == name)
        return self._delete(sa.delete(t.places).where(where))

    def list_places(self, map_id: str) -> list[dict[str, Any]]:
        query = sa.select(t.places.c.record).where(t.places.c.map_id == map_id)
        return self._records(query.order_by(t.places.c.name))

    def put_zone(self, map_id: str, record: dict[str, Any]) -> None:
        self._upsert(t.zones, id=record["id"], map_id=map_id, record=json.dumps(record))

    def delete_zone(self, map_id: str, zone_id: str) -> bool:
        where = (t.zones.c.map_id == map_id) & (t.zones.c.id == zone_id)
        return self._delete(sa.delete(t.zones).where(where))

    def list_zones(self, map_id: str) -> list[dict[str, Any]]:
        query = sa.select(t.zones.c.record).where(t.zones.c.map_id == map_id)
        return self._records(query.order_by(t.zones.c.id))

    def delete_map_features(self, map_id: str) -> None:
        """Forget a deleted map's places and zones (one transaction)."""
        with self.transaction() as db:
            db.execute(sa.delete(t.places).where(t.places.c.map_id == map_id))
            db.execute(sa.delete(t.zones).where(t.zones.c.map_id == map_id))

    # --- VDA 5050 orders ------------------------------------------------------------------

    def put_vda_order(self, record: dict[str, Any]) -> None:
        self._upsert(t.vda_orders, order_id=record["orderId"], created_at=record["created_at"],
                     record=json.dumps(record))  # fmt: skip

    def list_vda_orders(self) -> list[dict[str, Any]]:
        oldest = (t.vda_orders.c.created_at, t.vda_orders.c.order_id)
        return self._records(sa.select(t.vda_orders.c.record).order_by(*oldest))

    def put_fleet_robot(self, record: dict[str, Any]) -> None:
        self._upsert(t.fleet_robots, robot_id=record["robotId"], record=json.dumps(record))

    def list_fleet_robots(self) -> list[dict[str, Any]]:
        query = sa.select(t.fleet_robots.c.record).order_by(t.fleet_robots.c.robot_id)
        return self._records(query)

    # --- sessions (checkpoints) ---------------------------------------------------------

    def put_session(self, record: dict[str, Any]) -> None:
        self._upsert(t.sessions, id=record["id"], created_at=record["created_at"],
                     record=json.dumps(record))  # fmt: skip

    def get_session(self, session_id: str) -> dict[str, Any] | None:
        return self._record(sa.select(t.sessions.c.record).where(t.sessions.c.id == session_id))

    def list_sessions(self) -> list[dict[str, Any]]:
        newest = (t.sessions.c.created_at.desc(), t.sessions.c.id)
        return self._records(sa.select(t.sessions.c.record).order_by(*newest))

    def delete_session(self, session_id: str) -> None:
        self._delete(sa.delete(t.sessions).where(t.sessions.c.id == session_id))
