"""Map folders and index at startup (``MapStore.reconcile``) on the embedded SQLite index, where
the server is alone, and on a shared Postgres, where other servers save meanwhile."""

from __future__ import annotations

import os
import time

import pytest

from server.storage.files import TEMP_PREFIX, remove_temporaries
from server.storage.maps import SHARED_ORPHAN_AGE_S, MapStore
from server.storage.store import Store
from slamcore.grid import OccupancyGrid


@pytest.fixture(params=["sqlite", "postgres"])
def store(request, tmp_path):
    if request.param == "sqlite":
        index = Store(tmp_path / "index.sqlite")
    else:
        index = Store(request.getfixturevalue("postgres").new_database())
    yield index
    index.close()


def _grid() -> OccupancyGrid:
    return OccupancyGrid(0.05, 20, 10, (0.0, 0.0), grow=False)


def _age(path, seconds: float) -> None:
    then = time.time() - seconds
    os.utime(path, (then, then))


def test_a_row_without_files_is_forgotten_alone_but_kept_when_shared(store, tmp_path):
    saved = MapStore(tmp_path / "maps-a", store).save_grid("ward", _grid(), None, "test")
    MapStore(tmp_path / "maps-b", store).reconcile()  # a data folder without that map
    kept = [meta["id"] for meta in store.list_maps()]
    assert kept == ([saved["id"]] if store.shared else [])


def test_a_fresh_unindexed_folder_is_left_to_its_saving_server_when_shared(store, tmp_path):
    maps = MapStore(tmp_path / "maps", store)
    saved = maps.save_grid("ward", _grid(), None, "test")
    store.delete_map(saved["id"])  # as if the saving server had not inserted its row yet
    maps.reconcile()
    assert (store.get_map(saved["id"]) is None) == store.shared
    _age(tmp_path / "maps" / saved["id"], SHARED_ORPHAN_AGE_S + 1)
    maps.reconcile()  # old enough: no save is in flight, so it is indexed
    assert store.get_map(saved["id"])["name"] == "ward"


def test_only_temporaries_older_than_a_write_in_flight_are_removed(tmp_path):
    fresh, stale = tmp_path / f"{TEMP_PREFIX}fresh", tmp_path / f"{TEMP_PREFIX}stale"
    fresh.mkdir()
    stale.mkdir()
    _age(stale, 120.0)
    assert remove_temporaries(tmp_path, older_than_s=60.0) == 1
    assert fresh.exists() and not stale.exists()
    assert remove_temporaries(tmp_path) == 1 and not fresh.exists()
