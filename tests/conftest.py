"""Shared fixtures: dataset location (tests skip clearly when it is absent), and a real
throw-away PostgreSQL (:mod:`tests.postgres_server`) for the store tests."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from slamcore.datasets import datasets_dir
from tests.postgres_server import PostgresCluster, PostgresUnavailable, postgres_cluster


@pytest.fixture(scope="session")
def datasets() -> Path:
    root = datasets_dir()
    if root is None:
        pytest.skip("CARMEN datasets not found: set SLAM_DATASETS or provide ../shared/datasets")
    return root


@pytest.fixture(scope="session")
def postgres() -> Iterator[PostgresCluster]:
    """One cluster for the whole run; skipped where Postgres is missing, except in CI."""
    try:
        with postgres_cluster() as cluster:
            yield cluster
    except PostgresUnavailable as exc:
        if os.environ.get("CI"):
            pytest.fail(f"CI must run the Postgres tests: {exc}")
        pytest.skip(str(exc))
