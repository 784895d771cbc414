"""Node-failure recovery of the Ray backend: how long a robot goes without poses when its node dies.

Per trial: a Ray cluster on loopback (a head and one more node, 1 CPU each, ``ray start`` in
processes of their own: ``tests/ray_cluster.py``), ``slam serve`` with ``SLAM_BACKEND=ray``,
and two robots streaming in real time over the ingest WebSocket (odometry at 50 Hz, TiM781
scans at 10 Hz in the hospital world, as ``load.py``). Their sessions' actors are spread over the
two nodes. After ``--kill-at`` seconds the second node is killed (SIGKILL to its raylet and every
process of the node, its actor workers included: a machine losing power).

Per trial, one JSON line:

- ``recovery_s``: from the kill to the first pose the resumed session sends (``resumed: true``);
- ``gap_s``: the longest time the doomed robot waited between two poses around the kill;
- ``scans_without_pose``: its scans answered ``dropped`` or ``error`` (or not at all);
- ``survivor_gap_s``: the same longest wait for the robot on the head node;
- ``first_scan_after_resume_has_pose``: the first reply the resumed actor sent (the one with
  ``resumed: true``, often to the scan that met the failure) is a pose with numbers;
- ``after_resume``: the replies after it by type (``dropped``: scans the full queue shed while
  the session caught up; ``error`` would be a scan that failed).

    NUMBA_CACHE_DIR=.venv/numba-cache .venv/bin/python ops/bench/ray_failover.py --trials 3
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import httpx
import numpy as np
import ray
import websockets

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from ops.bench.load import send_in_real_time, simulate, start_server  # noqa: E402
from tests.ray_cluster import ray_cluster, wait_for_nodes  # noqa: E402
from tests.server_fixtures import free_port  # noqa: E402

TARGET_S = 10.0


async def stream(url: str, session_id: str, messages, start: float, log: list) -> None:
    """One robot in real time; ``log`` gets ``(send time, reply time, reply)`` per scan."""
    sent: dict[int, float] = {}
    async with websockets.connect(f"{url}/api/v1/sessions/{session_id}/ingest") as socket:

        async def read() -> None:
            async for text in socket:
                reply = json.loads(text)
                if reply.get("id") in sent:
                    log.append((sent[reply["id"]], time.perf_counter(), reply))

        reader = asyncio.create_task(read())
        await send_in_real_time(socket, messages, start, sent)
        for _ in range(200):  # the replies of the last scans
            if len(log) >= len(sent):
                break
            await asyncio.sleep(0.1)
        reader.cancel()


async def kill_later(cluster, at: float, box: dict) -> None:
    await asyncio.sleep(max(0.0, at - time.perf_counter()))
    box["killed"] = time.perf_counter()
    cluster.kill_node(1)


def _is_pose(reply: dict) -> bool:
    return reply["type"] == "pose" and reply.get("x") is not None


def longest_gap(log: list, around: float | None = None) -> float:
    """Longest wait (s) between two pose replies (counting from ``around`` when given)."""
    times = sorted(received for _, received, reply in log if reply["type"] == "pose")
    if around is not None:
        times = sorted([around, *times])
    return float(np.max(np.diff(times))) if len(times) > 1 else float("nan")


async def trial(url: str, cluster, messages, laser, kill_after_s: float) -> dict:
    async with httpx.AsyncClient(base_url=url, timeout=120) as client:
        ids = []
        for index in range(2):
            body = {"robot_id": f"failover-{index}", "laser": laser, "seed": index,
                    "config": {"filter": {"particles": 30}}}  # fmt: skip
            response = await client.post("/api/v1/sessions", json=body)
            response.raise_for_status()
            ids.append(response.json()["id"])
        nodes = [(await client.get(f"/api/v1/sessions/{i}")).json()["node"] for i in ids]
        head = ray.get_runtime_context().get_node_id()
        doomed, survivor = (ids[0], ids[1]) if nodes[1] == head else (ids[1], ids[0])
        assert len(set(nodes)) == 2, f"both sessions landed on one node: {nodes}"
        logs = {i: [] for i in ids}
        box: dict = {}
        start = time.perf_counter() + 0.5
        ws = url.replace("http", "ws", 1)
        await asyncio.gather(
            *(stream(ws, i, messages, start, logs[i]) for i in ids),
            kill_later(cluster, start + kill_after_s, box),
        )
        status = (await client.get(f"/api/v1/sessions/{doomed}")).json()
        for i in ids:
            await client.delete(f"/api/v1/sessions/{i}")
    killed = box["killed"]
    by_arrival = sorted(logs[doomed], key=lambda r: r[1])
    resumed = [received for _, received, reply in by_arrival if reply.get("resumed")]
    after_resume = [
        reply for _, received, reply in by_arrival if resumed and received >= resumed[0]
    ]
    n_scans = sum(1 for m in messages if m[2])
    return {
        "recovery_s": round(min(resumed) - killed, 2) if resumed else None,
        "gap_s": round(longest_gap(logs[doomed], killed), 2),
        "scans_without_pose": n_scans
        - sum(1 for _, _, reply in logs[doomed] if reply["type"] == "pose"),
        "scans": n_scans,
        "survivor_gap_s": round(longest_gap(logs[survivor]), 3),
        "survivor_scans_without_pose": n_scans
        - sum(1 for _, _, reply in logs[survivor] if reply["type"] == "pose"),
        "first_scan_after_resume_has_pose": bool(after_resume and _is_pose(after_resume[0])),
        "after_resume": dict(Counter(reply["type"] for reply in after_resume[1:])),
        "status_after": status["status"],
        "moved_to_head": status["node"] == head,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=3)
    parser.add_argument("--duration", type=float, default=20.0, help="seconds of driving")
    parser.add_argument("--kill-at", type=float, default=8.0, help="seconds into the drive")
    parser.add_argument("--checkpoint-interval", type=float, default=2.0, help="seconds")
    args = parser.parse_args()
    os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".venv" / "numba-cache"))
    messages, laser = simulate(args.duration, 10.0, 50.0, False)
    recoveries = []
    for index in range(args.trials):
        with tempfile.TemporaryDirectory() as data_dir, ray_cluster(n_nodes=2) as cluster:
            env = {"SLAM_BACKEND": "ray", "SLAM_RAY_ADDRESS": cluster.address,
                   "SLAM_CHECKPOINT_INTERVAL_S": str(args.checkpoint_interval)}  # fmt: skip
            port = free_port()
            process = start_server(Path(data_dir), port, 32, env)
            try:
                ray.init(address=cluster.address, logging_level="ERROR", log_to_driver=False)
                wait_for_nodes(2)
                result = asyncio.run(
                    trial(f"http://127.0.0.1:{port}", cluster, messages, laser, args.kill_at)
                )
            finally:
                ray.shutdown()
                process.terminate()
                with contextlib.suppress(subprocess.TimeoutExpired):
                    process.wait(30)
        result |= {"trial": index, "loadavg_1m": round(os.getloadavg()[0], 2)}
        print(json.dumps(result), flush=True)
        recoveries.append(result["recovery_s"])
    known = [r for r in recoveries if r is not None]
    print(json.dumps({
        "recovery_s_max": max(known) if known else None,
        "recovered": f"{len(known)} of {len(recoveries)}",
        "target_s": TARGET_S,
        "met": len(known) == len(recoveries) and max(known) <= TARGET_S,
    }))  # fmt: skip


if __name__ == "__main__":
    main()
