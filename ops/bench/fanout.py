"""Run a benchmark's independent jobs here (serially or in processes) or as Ray tasks.

``--ray ADDRESS`` in ``ops/bench/worlds.py`` and ``ops/experiments/ablation.py`` sends each job
to a Ray cluster as a task of ``cpus_per_task`` CPUs, so that a sweep spreads over every node.
The nodes must import this checkout (the same path, or the package installed) and, for jobs that
write files, share the folder they write to. Results come back as they finish, in any order.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterable, Iterator
from typing import Any


def fan_out(
    function: Callable[[Any], Any],
    jobs: Iterable[Any],
    ray_address: str | None = None,
    processes: int = 1,
    cpus_per_task: float = 1.0,
) -> Iterator[Any]:
    """``function(job)`` for every job; with ``ray_address`` as Ray tasks on that cluster,
    else in ``processes`` worker processes (1: in this one). Yields results as they finish."""
    jobs = list(jobs)
    if ray_address is not None:
        yield from _on_ray(function, jobs, ray_address, cpus_per_task)
    elif processes > 1:
        with multiprocessing.Pool(processes) as pool:
            yield from pool.imap_unordered(function, jobs)
    else:
        for job in jobs:
            yield function(job)


def _on_ray(
    function: Callable[[Any], Any], jobs: list, address: str, cpus_per_task: float
) -> Iterator[Any]:
    import ray  # only sweeps on a cluster need Ray

    connected_here = not ray.is_initialized()
    if connected_here:
        ray.init(address=address, logging_level="WARNING", log_to_driver=False)
    try:
        task = ray.remote(num_cpus=cpus_per_task, max_retries=1)(function)
        pending = [task.remote(job) for job in jobs]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        if connected_here:
            ray.shutdown()
