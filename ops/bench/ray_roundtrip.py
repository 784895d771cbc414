"""What one engine call costs the Ray backend beyond the engine: an actor round trip.

A one-node loopback cluster (``tests/ray_cluster.py``) and an actor that answers at once. Times
``ray.get(actor.method.remote(...))`` from this process, as a session's worker thread does it:
an empty call, and one carrying what a scan call carries (an 811-beam TiM781 scan and five
odometry messages held back with it, as ``RemoteEngine`` sends them) and answering a pose
estimate. Prints one JSON line per call kind (p50, p99 in ms).

    NUMBA_CACHE_DIR=.venv/numba-cache .venv/bin/python ops/bench/ray_roundtrip.py --calls 500
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import ray

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from slamcore.types import LaserScan, Odometry, PoseEstimate  # noqa: E402
from tests.ray_cluster import ray_cluster  # noqa: E402

N_BEAMS = 811


class Echo:
    """Answers a call with its last argument (the work of an engine left out)."""

    def call(self, *args):
        return args[-1] if args else None


def scan_call_arguments() -> tuple:
    """``(backlog, name, args, estimate)``: a scan call's payload and a pose to answer."""
    scan = LaserScan.create(1.0, np.full(N_BEAMS, 5.0, np.float32), -2.356, 0.00582, 0.05, 25.0)
    backlog = [("add_odometry", (Odometry.create(0.9 + 0.02 * i, 0.1 * i, 0.0, 0.0),))
               for i in range(5)]  # fmt: skip
    estimate = PoseEstimate(1.0, 0.5, 0.0, 0.0, np.eye(3) * 1e-4, 30.0, True, 0.9, 0.01,
                            {"odometry": 1.0, "lidar": 1.0})  # fmt: skip
    return backlog, "add_scan", (scan,), estimate


def time_calls(actor, args: tuple, calls: int) -> dict:
    ray.get(actor.call.remote(*args))  # the first call sets up the connection
    times = []
    for _ in range(calls):
        started = time.perf_counter()
        ray.get(actor.call.remote(*args))
        times.append(time.perf_counter() - started)
    ms = np.asarray(times) * 1e3
    return {"p50_ms": round(float(np.percentile(ms, 50)), 2),
            "p99_ms": round(float(np.percentile(ms, 99)), 2)}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=500)
    args = parser.parse_args()
    with ray_cluster(n_nodes=1) as cluster:
        ray.init(address=cluster.address, logging_level="ERROR", log_to_driver=False)
        try:
            actor = ray.remote(num_cpus=0.1)(Echo).remote()
            for kind, call_args in (("empty", ()), ("scan", scan_call_arguments())):
                result = {"call": kind, "calls": args.calls} | time_calls(
                    actor, call_args, args.calls
                )
                result["loadavg_1m"] = round(os.getloadavg()[0], 2)
                print(json.dumps(result), flush=True)
        finally:
            ray.shutdown()


if __name__ == "__main__":
    main()
