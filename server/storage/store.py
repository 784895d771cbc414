"""SQLite index (WAL mode) of saved maps (with their places and keep-out zones), replay jobs,
delivery orders (the first kind and VDA 5050 orders) and stored sessions.

The files themselves live in the data folder and are written atomically
(:mod:`server.storage.files`); the index only points at them, so a restart finds every map and job
that was committed.
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from pathlib import Path
from typing import Any

SCHEMA = """
CREATE TABLE IF NOT EXISTS maps (
    id TEXT PRIMARY KEY,
    name TEXT NOT NULL UNIQUE,
    created_at REAL NOT NULL,
    meta TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY,
    created_at REAL NOT NULL,
    status TEXT NOT NULL,
    record TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS orders (
    id TEXT PRIMARY KEY,
    created_at REAL NOT NULL,
    record TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS places (
    map_id TEXT NOT NULL,
    name TEXT NOT NULL,
    record TEXT NOT NULL,
    PRIMARY KEY (map_id, name)
);
CREATE TABLE IF NOT EXISTS zones (
    id TEXT PRIMARY KEY,
    map_id TEXT NOT NULL,
    record TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS vda_orders (
    order_id TEXT PRIMARY KEY,
    created_at REAL NOT NULL,
    record TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS fleet_robots (
    robot_id TEXT PRIMARY KEY,
    record TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS sessions (
    id TEXT PRIMARY KEY,
    created_at REAL NOT NULL,
    record TEXT NOT NULL
);
"""


class Store:
    """Thread-safe wrapper of one SQLite connection; every call is a short transaction."""

    def __init__(self, path: Path) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self._db = sqlite3.connect(path, check_same_thread=False, isolation_level=None)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")
        self._db.execute("PRAGMA busy_timeout=5000")
        self._db.executescript(SCHEMA)

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def journal_mode(self) -> str:
        with self._lock:
            return str(self._db.execute("PRAGMA journal_mode").fetchone()[0])

    # --- maps ---------------------------------------------------------------------------

    def insert_map(self, map_id: str, name: str, meta: dict[str, Any]) -> bool:
        """Index a new map; ``False`` (and nothing written) when its id or name is taken.

        Never replaces a row: an acknowledged map keeps its name.
        """
        with self._lock:
            try:
                self._db.execute(
                    "INSERT INTO maps (id, name, created_at, meta) VALUES (?, ?, ?, ?)",
                    (map_id, name, float(meta.get("created_at", time.time())), json.dumps(meta)),
                )
            except sqlite3.IntegrityError:
                return False
        return True

    def get_map(self, map_id: str) -> dict[str, Any] | None:
        with self._lock:
            row = self._db.execute("SELECT meta FROM maps WHERE id = ?", (map_id,)).fetchone()
        return None if row is None else json.loads(row[0])

    def map_name_taken(self, name: str) -> bool:
        with self._lock:
            row = self._db.execute("SELECT 1 FROM maps WHERE name = ?", (name,)).fetchone()
        return row is not None

    def list_maps(self) -> list[dict[str, Any]]:
        with self._lock:
            rows = self._db.execute("SELECT meta FROM maps ORDER BY created_at DESC").fetchall()
        return [json.loads(row[0]) for row in rows]

    def delete_map(self, map_id: str) -> bool:
        with self._lock:
            cursor = self._db.execute("DELETE FROM maps WHERE id = ?", (map_id,))
        return cursor.rowcount > 0

    # --- jobs ---------------------------------------------------------------------------

    def put_job(self, record: dict[str, Any]) -> None:
        with self._lock:
            self._db.execute(
                "INSERT OR REPLACE INTO jobs (id, created_at, status, record) VALUES (?, ?, ?, ?)",
                (record["id"], record["created_at"], record["status"], json.dumps(record)),
            )

    def get_job(self, job_id: str) -> dict[str, Any] | None:
        with self._lock:
            row = self._db.execute("SELECT record FROM jobs WHERE id = ?", (job_id,)).fetchone()
        return None if row is None else json.loads(row[0])

    def list_jobs(self) -> list[dict[str, Any]]:
        with self._lock:
            rows = self._db.execute("SELECT record FROM jobs ORDER BY created_at DESC").fetchall()
        return [json.loads(row[0]) for row in rows]

    # --- delivery orders ----------------------------------------------------------------

    def put_order(self, record: dict[str, Any]) -> None:
        with self._lock:
            self._db.execute(
                "INSERT OR REPLACE INTO orders (id, created_at, record) VALUES (?, ?, ?)",
                (record["id"], record["created_at"], json.dumps(record)),
            )

    def list_orders(self) -> list[dict[str, Any]]:
        with self._lock:
            rows = self._db.execute("SELECT record FROM orders ORDER BY created_at").fetchall()
        return [json.loads(row[0]) for row in rows]

    # --- places and keep-out zones of saved maps -----------------------------------------

    def put_place(self, map_id: str, record: dict[str, Any]) -> None:
        with self._lock:
            self._db.execute(
                "INSERT OR REPLACE INTO places (map_id, name, record) VALUES (?, ?, ?)",
                (map_id, record["name"], json.dumps(record)),
            )

    def delete_place(self, map_id: str, name: str) -> bool:
        with self._lock:
            cursor = self._db.execute(
                "DELETE FROM places WHERE map_id = ? AND name = ?", (map_id, name)
            )
        return cursor.rowcount > 0

    def list_places(self, map_id: str) -> list[dict[str, Any]]:
        with self._lock:
            rows = self._db.execute(
                "SELECT record FROM places WHERE map_id = ? ORDER BY name", (map_id,)
            ).fetchall()
        return [json.loads(row[0]) for row in rows]

    def put_zone(self, map_id: str, record: dict[str, Any]) -> None:
        with self._lock:
            self._db.execute(
                "INSERT OR REPLACE INTO zones (id, map_id, record) VALUES (?, ?, ?)",
                (record["id"], map_id, json.dumps(record)),
            )

    def delete_zone(self, map_id: str, zone_id: str) -> bool:
        with self._lock:
            cursor = self._db.execute(
                "DELETE FROM zones WHERE map_id = ? AND id = ?", (map_id, zone_id)
            )
        return cursor.rowcount > 0

    def list_zones(self, map_id: str) -> list[dict[str, Any]]:
        with self._lock:
            rows = self._db.execute(
                "SELECT record FROM zones WHERE map_id = ? ORDER BY id", (map_id,)
            ).fetchall()
        return [json.loads(row[0]) for row in rows]

    def delete_map_features(self, map_id: str) -> None:
        """Forget a deleted map's places and zones."""
        with self._lock:
            self._db.execute("DELETE FROM places WHERE map_id = ?", (map_id,))
            self._db.execute("DELETE FROM zones WHERE map_id = ?", (map_id,))

    # --- VDA 5050 orders ------------------------------------------------------------------

    def put_vda_order(self, record: dict[str, Any]) -> None:
        with self._lock:
            self._db.execute(
                "INSERT OR REPLACE INTO vda_orders (order_id, created_at, record) VALUES (?, ?, ?)",
                (record["orderId"], record["created_at"], json.dumps(record)),
            )

    def list_vda_orders(self) -> list[dict[str, Any]]:
        with self._lock:
            rows = self._db.execute("SELECT record FROM vda_orders ORDER BY created_at").fetchall()
        return [json.loads(row[0]) for row in rows]

    def put_fleet_robot(self, record: dict[str, Any]) -> None:
        with self._lock:
            self._db.execute(
                "INSERT OR REPLACE INTO fleet_robots (robot_id, record) VALUES (?, ?)",
                (record["robotId"], json.dumps(record)),
            )

    def list_fleet_robots(self) -> list[dict[str, Any]]:
        with self._lock:
            rows = self._db.execute("SELECT record FROM fleet_robots ORDER BY robot_id").fetchall()
        return [json.loads(row[0]) for row in rows]

    # --- sessions (checkpoints) ---------------------------------------------------------

    def put_session(self, record: dict[str, Any]) -> None:
        with self._lock:
            self._db.execute(
                "INSERT OR REPLACE INTO sessions (id, created_at, record) VALUES (?, ?, ?)",
                (record["id"], record["created_at"], json.dumps(record)),
            )

    def get_session(self, session_id: str) -> dict[str, Any] | None:
        with self._lock:
            row = self._db.execute(
                "SELECT record FROM sessions WHERE id = ?", (session_id,)
            ).fetchone()
        return None if row is None else json.loads(row[0])

    def list_sessions(self) -> list[dict[str, Any]]:
        with self._lock:
            rows = self._db.execute(
                "SELECT record FROM sessions ORDER BY created_at DESC"
            ).fetchall()
        return [json.loads(row[0]) for row in rows]

    def delete_session(self, session_id: str) -> None:
        with self._lock:
            self._db.execute("DELETE FROM sessions WHERE id = ?", (session_id,))
