"""The index (``server.storage.store``) and robot ownership, the same tests on SQLite and on a
real Postgres (``initdb`` + ``pg_ctl``, :mod:`tests.postgres_server`)."""

from __future__ import annotations

import sqlite3
import threading
import time

import pytest
import sqlalchemy as sa
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from pydantic import ValidationError

from server.errors import Conflict
from server.settings import Settings
from server.storage.database import alembic_config, open_engine, sqlite_url, upgrade
from server.storage.ownership import Ownership
from server.storage.schema import metadata
from server.storage.store import Store

BACKENDS = ["sqlite", "postgres"]


def _url(backend: str, request, tmp_path) -> str:
    if backend == "sqlite":
        return sqlite_url(tmp_path / f"index-{time.monotonic_ns()}.sqlite")
    return request.getfixturevalue("postgres").new_database()


@pytest.fixture(params=BACKENDS)
def store(request, tmp_path):
    index = Store(_url(request.param, request, tmp_path))
    yield index
    index.close()


def _meta(map_id: str, name: str, created_at: float) -> dict:
    return {"id": map_id, "name": name, "created_at": created_at, "width": 3}


def test_a_map_row_is_never_replaced_and_its_name_stays_unique(store):
    assert store.insert_map("m1", "ward", _meta("m1", "ward", 1.0))
    assert not store.insert_map("m2", "ward", _meta("m2", "ward", 2.0))  # name taken
    assert not store.insert_map("m1", "other", _meta("m1", "other", 3.0))  # id taken
    assert store.get_map("m1") == _meta("m1", "ward", 1.0)
    assert store.get_map("m2") is None
    assert store.map_name_taken("ward") and not store.map_name_taken("Ward")


def test_maps_list_newest_first_and_a_deleted_map_forgets_its_places(store):
    for index, name in enumerate(("a", "b", "c")):
        store.insert_map(f"m{index}", name, _meta(f"m{index}", name, float(index)))
    assert [meta["name"] for meta in store.list_maps()] == ["c", "b", "a"]
    store.put_place("m1", {"name": "door", "x": 1.0})
    store.put_zone("m1", {"id": "z1", "polygon": [[0, 0], [1, 0], [1, 1]]})
    assert store.delete_map("m1") and not store.delete_map("m1")
    store.delete_map_features("m1")
    assert store.list_places("m1") == [] and store.list_zones("m1") == []
    assert [meta["name"] for meta in store.list_maps()] == ["c", "a"]


def test_puts_replace_the_record_with_the_same_key(store):
    store.put_job({"id": "j1", "created_at": 5.0, "status": "queued"})
    store.put_job({"id": "j1", "created_at": 5.0, "status": "done", "result": {"n": 1}})
    store.put_job({"id": "j2", "created_at": 6.0, "status": "running"})
    assert store.get_job("j1") == {"id": "j1", "created_at": 5.0, "status": "done",
                                   "result": {"n": 1}}  # fmt: skip
    assert [job["id"] for job in store.list_jobs()] == ["j2", "j1"]
    store.put_order({"id": "o2", "created_at": 2.0, "state": "new"})
    store.put_order({"id": "o1", "created_at": 1.0, "state": "new"})
    store.put_order({"id": "o1", "created_at": 1.0, "state": "done"})
    assert [(o["id"], o["state"]) for o in store.list_orders()] == [("o1", "done"), ("o2", "new")]
    store.put_session({"id": "s1", "created_at": 1.0, "robot_id": "r1", "checkpoint_at": None})
    store.put_session({"id": "s1", "created_at": 1.0, "robot_id": "r1", "checkpoint_at": 9.5})
    assert store.get_session("s1")["checkpoint_at"] == 9.5
    assert [s["id"] for s in store.list_sessions()] == ["s1"]
    store.delete_session("s1")
    assert store.get_session("s1") is None and store.list_sessions() == []


def test_places_zones_and_robots_sort_byte_wise_on_both_databases(store):
    names = ["b", "B", "_x", "a", "Ä", "10", "9"]
    for name in names:
        store.put_place("m", {"name": name})
        store.put_zone("m", {"id": name})
        store.put_fleet_robot({"robotId": name})
    byte_order = sorted(names, key=lambda name: name.encode())
    assert [p["name"] for p in store.list_places("m")] == byte_order
    assert [z["id"] for z in store.list_zones("m")] == byte_order
    assert [r["robotId"] for r in store.list_fleet_robots()] == byte_order
    assert store.delete_place("m", "B") and not store.delete_place("m", "B")
    assert store.delete_zone("m", "a") and not store.delete_zone("other-map", "b")
    assert len(store.list_places("m")) == len(names) - 1


def test_vda_orders_keep_their_latest_record_oldest_first(store):
    store.put_vda_order({"orderId": "v2", "created_at": 2.0, "orderUpdateId": 0})
    store.put_vda_order({"orderId": "v1", "created_at": 1.0, "orderUpdateId": 0})
    store.put_vda_order({"orderId": "v1", "created_at": 1.0, "orderUpdateId": 3})
    orders = store.list_vda_orders()
    assert [(o["orderId"], o["orderUpdateId"]) for o in orders] == [("v1", 3), ("v2", 0)]


def test_of_many_concurrent_saves_under_one_name_exactly_one_is_indexed(store):
    start = threading.Barrier(8)
    results = []

    def insert(index: int) -> None:
        start.wait()
        results.append(store.insert_map(f"m{index}", "same", _meta(f"m{index}", "same", 1.0)))

    threads = [threading.Thread(target=insert, args=(i,)) for i in range(8)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(30)
    assert sorted(results) == [False] * 7 + [True]
    assert len(store.list_maps()) == 1


def test_a_robot_held_by_one_server_is_refused_to_another_until_released(store):
    first, second = Ownership(store, "server-a"), Ownership(store, "server-b")
    first.claim("robot-1")
    first.claim("robot-1")  # again: renews
    with pytest.raises(Conflict) as refused:
        second.claim("robot-1")
    assert refused.value.field == "robot_id" and "server-a" in refused.value.message
    assert first.holder("robot-1") == "server-a"
    second.release("robot-1")  # not its claim: nothing happens
    assert first.holder("robot-1") == "server-a"
    first.release("robot-1")
    second.claim("robot-1")
    assert first.holder("robot-1") == "server-b"


def test_a_lease_not_renewed_runs_out_and_frees_the_robot(store):
    dead = Ownership(store, "dead-server", lease_s=0.2)
    alive = Ownership(store, "alive-server")  # 30 s: its claims cannot lapse in the test
    dead.claim("robot-1")
    alive.claim("robot-2")
    time.sleep(0.3)  # waits out the lease; nothing is timed
    alive.heartbeat(["robot-2"])
    assert dead.holder("robot-1") is None and alive.holder("robot-2") == "alive-server"
    alive.claim("robot-1")
    assert alive.holder("robot-1") == "alive-server"
    with pytest.raises(Conflict):
        dead.claim("robot-1")


def test_a_heartbeat_drops_the_claims_on_robots_no_longer_live(store):
    server = Ownership(store, "server-a")
    for robot in ("r1", "r2", "r3"):
        server.claim(robot)
    server.heartbeat(["r2"])
    assert [server.holder(r) for r in ("r1", "r2", "r3")] == [None, "server-a", None]
    server.heartbeat([])
    assert server.holder("r2") is None
    Ownership(store, "server-b").claim("r4")
    server.release_all(everyone=True)
    assert server.holder("r4") is None


def test_of_two_servers_claiming_one_free_robot_at_once_exactly_one_wins(store):
    servers = [Ownership(store, f"server-{i}") for i in range(6)]
    start = threading.Barrier(len(servers))
    won, refused = [], []

    def claim(server: Ownership) -> None:
        start.wait()
        try:
            server.claim("robot-1")
            won.append(server.server_id)
        except Conflict:
            refused.append(server.server_id)

    threads = [threading.Thread(target=claim, args=(server,)) for server in servers]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(30)
    assert len(won) == 1 and len(refused) == len(servers) - 1
    assert servers[0].holder("robot-1") == won[0]


@pytest.mark.parametrize("backend", BACKENDS)
def test_the_migrations_build_exactly_the_schema_and_undo_it(backend, request, tmp_path):
    engine = sa.create_engine(_url(backend, request, tmp_path))
    try:
        upgrade(engine)
        with engine.connect() as connection:
            diff = compare_metadata(MigrationContext.configure(connection), metadata)
        assert diff == []
        upgrade(engine)  # at head already: nothing to do
        with engine.connect() as connection:
            assert MigrationContext.configure(connection).get_current_revision() == "0001"
        with engine.begin() as connection:
            command.downgrade(alembic_config(connection), "base")
        assert set(sa.inspect(engine).get_table_names()) == {"alembic_version"}
    finally:
        engine.dispose()


def test_the_postgres_index_is_migrated_at_open_and_sqlite_is_created(postgres, tmp_path):
    engine = open_engine(postgres.new_database())
    with engine.connect() as connection:
        assert MigrationContext.configure(connection).get_current_revision() == "0001"
    engine.dispose()
    engine = open_engine(sqlite_url(tmp_path / "index.sqlite"))
    tables = set(sa.inspect(engine).get_table_names())
    assert tables == set(metadata.tables)
    engine.dispose()


def test_an_index_written_before_sqlalchemy_opens_with_its_rows(tmp_path):
    path = tmp_path / "index.sqlite"
    with sqlite3.connect(path) as old:  # the first index's own schema and rows
        old.execute("CREATE TABLE maps (id TEXT PRIMARY KEY, name TEXT NOT NULL UNIQUE, "
                    "created_at REAL NOT NULL, meta TEXT NOT NULL)")  # fmt: skip
        old.execute("CREATE TABLE places (map_id TEXT NOT NULL, name TEXT NOT NULL, "
                    "record TEXT NOT NULL, PRIMARY KEY (map_id, name))")  # fmt: skip
        old.execute("INSERT INTO maps VALUES ('m1', 'ward', 1.0, '{\"id\": \"m1\"}')")
        old.execute("INSERT INTO places VALUES ('m1', 'door', '{\"name\": \"door\"}')")
    old.close()
    store = Store(path)
    assert store.get_map("m1") == {"id": "m1"} and store.list_places("m1") == [{"name": "door"}]
    assert not store.insert_map("m2", "ward", {})
    Ownership(store, "me").claim("robot-1")  # the new table was added beside the old ones
    assert store.journal_mode() == "wal"
    store.close()
    with sqlite3.connect(path) as index:
        assert index.execute("PRAGMA integrity_check").fetchone() == ("ok",)


def test_a_database_url_other_than_postgres_or_sqlite_is_refused_naming_the_field():
    with pytest.raises(ValidationError) as refused:
        Settings(database_url="mysql://robot@db/slam")
    assert refused.value.errors()[0]["loc"] == ("database_url",)
    assert Settings(database_url="postgresql://u@h/db").database_url == "postgresql://u@h/db"


def test_a_server_is_named_by_its_setting_else_by_host_and_port():
    assert Settings(server_id="api-a", port=8000).resolved_server_id == "api-a"
    assert Settings(port=8000).resolved_server_id.endswith(":8000")
    assert Settings(port=0).resolved_server_id != Settings(port=8000).resolved_server_id
