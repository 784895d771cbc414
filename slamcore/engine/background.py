"""A filter update that runs in its own thread while the engine keeps tracking scans.

A live robot needs a pose for every scan within its scan interval, but one filter update of a
dense scan (811 beams, 30 particles) takes tens of milliseconds of CPU and, on a loaded
machine, several scan intervals of wall time. :meth:`SlamEngine.set_background_updates`
lets the update run in a thread of its own. Until it lands the engine's caller thread tracks
the next scans against a frozen copy of the pre-update best particle's map
(:meth:`TiledMapSet.snapshot`), starting from the update scan's tracked pose plus odometry.
When the update has landed, those scans' poses are moved by the correction the update made
at its scan (its best particle's pose against the tracked pose), as the trajectory records
of the scans after an update always hang from that update's pose.

The update thread owns the particles and the maps while it runs; the caller thread owns the
sensor intake, the odometry bookkeeping and everything here. Nothing else is shared.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field

import numpy as np

from slamcore.engine.tilemap import TiledMapSet

__all__ = ["UpdateInFlight", "run_in_thread"]


@dataclass(slots=True)
class UpdateInFlight:
    """What tracking reads while a filter update runs, and the poses it produced meanwhile.

    ``anchor`` is the update scan's tracked base pose (3,) (m, rad), ``timestamp`` its stamp
    (s); ``maps`` the one-particle copy of the best map before the update; ``poses`` (N, 3),
    ``weights`` (N,), ``n_effective``, ``step``, ``version`` and ``path_poses`` (step + 1, 3)
    (the best particle's path) the filter as it was (for the estimates' covariance, the
    counters and the trajectory); ``records`` the ``(stamp, base pose)`` of each scan
    tracked since, in order.
    """

    anchor: np.ndarray
    timestamp: float
    maps: TiledMapSet
    poses: np.ndarray
    weights: np.ndarray
    n_effective: float
    step: int
    version: int
    path_poses: np.ndarray
    records: list[tuple[float, np.ndarray]] = field(default_factory=list)
    future: Future | None = None


def run_in_thread(work: Callable[[], object], name: str, nice: int = 0) -> Future:
    """Start ``work()`` in a new daemon thread; its result or exception lands in the future.

    One short-lived thread per update (about one a second per robot): nothing to shut down
    when an engine is dropped. ``nice`` > 0 lowers the thread's CPU priority (Linux schedules
    threads by their own nice value), so that the tracking replies, the latency-critical
    work, get a busy CPU first; elsewhere it is ignored.
    """
    future: Future = Future()

    def run() -> None:
        if nice > 0:
            try:
                os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), nice)
            except (AttributeError, OSError):  # not Linux, or not allowed: normal priority
                pass
        try:
            future.set_result(work())
        except BaseException as exc:  # handed to the caller thread when the update lands
            future.set_exception(exc)

    threading.Thread(target=run, name=name, daemon=True).start()
    return future
