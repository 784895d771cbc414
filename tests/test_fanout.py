"""``ops/bench/fanout.py``: a sweep's jobs as Ray tasks on a real cluster give the local results."""

from __future__ import annotations

import os

import pytest

pytest.importorskip("ray", reason="ray is not installed (pip install -e '.[dev]' installs it)")

from ops.bench.fanout import fan_out  # noqa: E402
from tests.ray_cluster import ray_cluster, square_and_pid  # noqa: E402

# A function of an importable module: Ray's workers import it by name (pytest imports this file
# as ``test_fanout``, a name the workers cannot import).
square_and_where = square_and_pid


def test_fan_out_runs_the_jobs_locally_in_turn():
    results = list(fan_out(square_and_where, [1, 2, 3]))
    assert [value for value, _ in results] == [1, 4, 9]
    assert {pid for _, pid in results} == {os.getpid()}


def test_fan_out_on_ray_runs_every_job_once_in_ray_workers():
    with ray_cluster(n_nodes=1) as cluster:
        results = list(fan_out(square_and_where, range(6), ray_address=cluster.address))
    assert sorted(value for value, _ in results) == [0, 1, 4, 9, 16, 25]
    assert os.getpid() not in {pid for _, pid in results}
