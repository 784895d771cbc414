"""Which API server hosts which robot: a lease row per robot in the shared index.

A server claims a robot when it starts the robot's first live session and releases it when the
last one closes. While it runs it renews its leases (heartbeat); a server that dies without
releasing holds its robots only until their leases run out. A claim on a robot that another
server holds, with a lease still running, is refused with a 409 naming the holder.

The claim is one atomic statement, ``INSERT ... ON CONFLICT DO UPDATE ... WHERE`` (Postgres and
SQLite alike): of two servers claiming one free robot at once, exactly one wins.
"""

from __future__ import annotations

import time
from collections.abc import Iterable

import sqlalchemy as sa
from sqlalchemy.dialects import postgresql, sqlite

from server.errors import Conflict
from server.storage.schema import robot_owners as owners
from server.storage.store import Store

DEFAULT_LEASE_S = 30.0


class Ownership:
    """This server's claims on robots, under ``server_id``, with leases of ``lease_s`` seconds."""

    def __init__(self, store: Store, server_id: str, lease_s: float = DEFAULT_LEASE_S) -> None:
        if lease_s <= 0:
            raise ValueError("lease_s must be positive")
        self.store = store
        self.server_id = server_id
        self.lease_s = float(lease_s)

    def claim(self, robot_id: str) -> None:
        """Hold ``robot_id`` for this server (again: renews it); :class:`Conflict` if another
        server holds it with a lease still running."""
        now = time.time()
        dialect = postgresql if self.store.dialect == "postgresql" else sqlite
        row = {"robot_id": robot_id, "server_id": self.server_id, "claimed_at": now,
               "lease_until": now + self.lease_s}  # fmt: skip
        free = (owners.c.server_id == self.server_id) | (owners.c.lease_until < now)
        statement = (
            dialect.insert(owners)
            .values(**row)
            .on_conflict_do_update(
                index_elements=[owners.c.robot_id],
                set_={key: row[key] for key in ("server_id", "claimed_at", "lease_until")},
                where=free,
            )
        )
        with self.store.transaction() as db:
            db.execute(statement)
            holder = db.execute(self._holder_of(robot_id)).first()
        if holder is not None and holder.server_id != self.server_id:
            left = max(0.0, holder.lease_until - now)
            raise Conflict(
                f"robot {robot_id!r} is hosted by another server ({holder.server_id}); its "
                f"lease runs out in {left:.0f} s unless that server renews it",
                "robot_id",
            )

    def release(self, robot_id: str) -> None:
        """Let go of ``robot_id`` (nothing happens when another server holds it)."""
        mine = (owners.c.robot_id == robot_id) & (owners.c.server_id == self.server_id)
        with self.store.transaction() as db:
            db.execute(sa.delete(owners).where(mine))

    def heartbeat(self, robot_ids: Iterable[str]) -> None:
        """Renew the leases of ``robot_ids``; drop this server's claims on any other robot."""
        held = sorted(set(robot_ids))
        mine = owners.c.server_id == self.server_id
        with self.store.transaction() as db:
            db.execute(sa.delete(owners).where(mine & owners.c.robot_id.not_in(held)))
            if held:
                renewed = sa.update(owners).values(lease_until=time.time() + self.lease_s)
                db.execute(renewed.where(mine & owners.c.robot_id.in_(held)))

    def holder(self, robot_id: str) -> str | None:
        """The server holding ``robot_id`` with a running lease, or ``None``."""
        with self.store.transaction() as db:
            row = db.execute(self._holder_of(robot_id)).first()
        return row.server_id if row is not None and row.lease_until >= time.time() else None

    def release_all(self, everyone: bool = False) -> None:
        """Drop every claim of this server (at startup: leftovers of its previous run), or with
        ``everyone`` every server's (an index only this server uses)."""
        statement = sa.delete(owners)
        if not everyone:
            statement = statement.where(owners.c.server_id == self.server_id)
        with self.store.transaction() as db:
            db.execute(statement)

    @staticmethod
    def _holder_of(robot_id: str) -> sa.Select:
        return sa.select(owners.c.server_id, owners.c.lease_until).where(
            owners.c.robot_id == robot_id
        )
