"""Load benchmark of the SLAM server: N simulated robots on loopback, one viewer.

Each robot has its own session and sends, in real time through the ingest WebSocket, wheel
odometry at 50 Hz and LiDAR scans at 10 Hz (the simulator's ``hospital`` world with the TiM781
model: 811 beams, 270 degrees), and measures the scan-to-pose latency it sees (send to reply).
One viewer watches robot 0's live stream. The server runs as a separate process (``slam
serve``), whose CPU and peak RSS are read from /proc.

    NUMBA_CACHE_DIR=.venv/numba-cache .venv/bin/python ops/bench/load.py --robots 1 2 4 8

Prints one JSON line per N, and the largest N with zero dropped scans and odometry and
p99 < 100 ms. ``robots_per_core`` = N / server CPU (cores). The server answers a scan that
triggers a filter update with its tracked pose and runs the update afterwards (setting
``defer_filter_updates``; ``updates_answered_before_running`` counts them); ``--no-defer``
turns that off, so that those replies wait for the update. By default the update also runs
in a thread of its own while the robot's next scans are tracked (setting
``background_filter_updates``); ``--no-background`` runs it before the robot's next message.
Every robot sends the same drive; ``--stagger S`` starts robot i ``i S / N`` s late, so that
their filter updates (about every 0.75 s) do not all fall on the same scan.
``replies_after_update`` and ``after_update_p99_ms`` split the latencies by whether the reply
came right after an update scan (it may wait for that update) or not (``other_p99_ms``).
``--profile DIR`` also samples the server with py-spy during each N (dev dependency): once for
the thread holding the GIL (``-g``) and once for every thread that is not idle, writes the raw
stacks to DIR, and adds to the JSON line the share of the wall time the GIL was held, by whom
(event loop, session workers, other threads) and the functions that held it most.

``--backend ray`` runs the sessions' engines in Ray actors (``SLAM_BACKEND=ray``) on a cluster
of ``--ray-nodes`` nodes of 1 CPU each that it starts on loopback (``tests/ray_cluster.py``);
each session's actor holds ``--ray-session-cpus``. The JSON line then also has the cluster's
CPU (``cluster_cpu_percent``: raylets, GCS and the actors), and ``robots_per_core`` counts the
server's and the cluster's CPU together.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import websockets

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from server.features.demo import message_json  # noqa: E402
from slamcore.sim import LIDAR_PRESETS, Simulator, make_world  # noqa: E402
from tests.server_fixtures import free_port  # noqa: E402

P99_LIMIT_S = 0.100
BESIDE = {"running": 1.0, "postponed": 2.0}  # a reply's filter_update, for the table
PROFILE_HZ = 50


def simulate(duration_s: float, scan_hz: float, odom_hz: float, imu: bool):
    """Pre-built ingest messages ``(t, text, is_scan)`` and the laser description."""
    lidar = dataclasses.replace(LIDAR_PRESETS["tim781"], rate_hz=scan_hz)
    simulator = Simulator(make_world("hospital", seed=0), lidar=lidar, seed=1, odom_rate_hz=odom_hz)
    messages = []
    for event in simulator.stream(duration_s=duration_s):
        if event.kind == "imu" and not imu:
            continue
        text = json.dumps(message_json(event.message))
        messages.append((event.message.timestamp, text, event.kind == "scan"))
    return messages, simulator.laser_spec.to_dict()


def proc_cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def proc_schedstat(pid: int) -> tuple[float, float]:
    """Seconds on a CPU and seconds runnable but waiting for one, summed over all threads.

    The wait is the machine's doing (other processes, the load generator): a thread waiting
    for the GIL or a lock sleeps, and is not counted.
    """
    on_cpu = waiting = 0
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            fields = (task / "schedstat").read_text().split()
        except OSError:  # the thread ended meanwhile
            continue
        on_cpu += int(fields[0])
        waiting += int(fields[1])
    return on_cpu / 1e9, waiting / 1e9


def proc_rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return 0.0


def thread_role(name: str) -> str:
    """What a server thread is, from its name (uvicorn runs the event loop in MainThread)."""
    if name == "MainThread":
        return "event_loop"
    if name.startswith("session-"):
        return "session_workers"
    return "other"


def start_profilers(pid: int, seconds: float, out: Path, n_robots: int) -> list:
    """py-spy on the server for ``seconds``: GIL holders, and every thread that is not idle."""
    spy = Path(sys.executable).with_name("py-spy")
    processes = []
    for kind, flags in (("gil", ["-g"]), ("active", [])):
        path = out / f"n{n_robots}-{kind}.txt"
        command = [str(spy), "record", "-p", str(pid), "-d", str(int(seconds)), "-r",
                   str(PROFILE_HZ), "-f", "raw", "-t", "--nolineno", "--nonblocking",
                   "-o", str(path), *flags]  # fmt: skip
        processes.append((kind, path, subprocess.Popen(command, stdout=subprocess.DEVNULL,
                                                       stderr=subprocess.DEVNULL)))  # fmt: skip
    return processes


def summarize_profile(kind: str, path: Path, seconds: float) -> dict:
    """Share of wall time per thread role (GIL held, or on CPU) and the top leaf functions."""
    roles: dict[str, int] = {}
    leaves: dict[str, int] = {}
    for line in path.read_text().splitlines():
        stack, _, count = line.rpartition(" ")
        frames = stack.split(";")
        role = thread_role(frames[0].split(": ", 1)[-1])
        roles[role] = roles.get(role, 0) + int(count)
        leaves[frames[-1]] = leaves.get(frames[-1], 0) + int(count)
    samples = PROFILE_HZ * seconds
    summary = {f"{kind}_{role}": round(n / samples, 3) for role, n in sorted(roles.items())}
    if kind == "gil":
        summary["gil_held"] = round(sum(roles.values()) / samples, 3)
        top = sorted(leaves.items(), key=lambda item: -item[1])[:8]
        summary["gil_top"] = {name: round(n / samples, 3) for name, n in top}
    return summary


async def robot(url: str, session_id: str, messages, latencies: list, start: float) -> None:
    pending: dict[int, float] = {}
    async with websockets.connect(f"{url}/api/v1/sessions/{session_id}/ingest") as socket:

        async def read() -> None:
            follows = 0.0  # 1 for the reply after an update scan: it may wait for that update
            async for text in socket:
                reply = json.loads(text)
                sent = pending.pop(reply.get("id"), None)
                if sent is not None and reply["type"] == "pose":
                    deferred = float(bool(reply.get("filter_update_pending")))
                    beside = BESIDE.get(reply.get("filter_update"), 0.0)
                    latencies.append(
                        (time.perf_counter() - sent, reply["latency_s"], reply["elapsed_s"],
                         deferred, follows, beside)
                    )  # fmt: skip
                    follows = deferred

        reader = asyncio.create_task(read())
        await send_in_real_time(socket, messages, start, pending)
        for _ in range(50):  # let the last replies arrive
            if not pending:
                break
            await asyncio.sleep(0.1)
        reader.cancel()


async def send_in_real_time(socket, messages, start: float, sent: dict[int, float]) -> None:
    """Send ``messages`` ``(t, json text, is_scan)`` at their own pace from ``start``
    (``time.perf_counter()``); each scan gets its index as ``id`` and its send time in ``sent``."""
    t0 = messages[0][0]
    for index, (t, text, is_scan) in enumerate(messages):
        delay = start + (t - t0) - time.perf_counter()
        if delay > 0:
            await asyncio.sleep(delay)
        if is_scan:
            text = text[:-1] + f', "id": {index}}}'
            sent[index] = time.perf_counter()
        await socket.send(text)


async def viewer(url: str, session_id: str, counter: dict, until: float) -> None:
    async with websockets.connect(
        f"{url}/api/v1/sessions/{session_id}/stream", max_size=None
    ) as socket:
        while time.perf_counter() < until:
            try:
                text = await asyncio.wait_for(socket.recv(), timeout=1.0)
            except TimeoutError:
                continue
            counter["bytes"] += len(text)
            counter["messages"] += 1


async def run_load(
    url: str,
    n_robots: int,
    particles: int,
    messages,
    laser,
    stagger_s: float = 0.0,
    overrides: dict | None = None,
) -> dict:
    async with httpx.AsyncClient(base_url=url, timeout=120) as client:
        sessions = []
        for index in range(n_robots):
            config = {**(overrides or {}), "filter": {"particles": particles}}
            body = {"robot_id": f"bench-{index}", "laser": laser, "seed": index, "config": config}
            response = await client.post("/api/v1/sessions", json=body)
            response.raise_for_status()
            sessions.append(response.json()["id"])
        latencies: list[list[float]] = [[] for _ in range(n_robots)]
        duration = messages[-1][0] - messages[0][0]
        start = time.perf_counter() + 0.5
        counter = {"bytes": 0, "messages": 0}
        # Every robot drives the same route: without a stagger they all reach an update at the
        # same scan, so their updates run together (the worst case for the CPU).
        offsets = [i * stagger_s / n_robots for i in range(n_robots)]
        tasks = [robot(url.replace("http", "ws", 1), s, messages, latencies[i], start + offsets[i])
                 for i, s in enumerate(sessions)]  # fmt: skip
        tasks.append(viewer(url.replace("http", "ws", 1), sessions[0], counter, start + duration))
        await asyncio.gather(*tasks)
        stats = [(await client.get(f"/api/v1/sessions/{s}")).json()["stats"] for s in sessions]
        for s in sessions:
            await client.delete(f"/api/v1/sessions/{s}")
    rows = [row for robot_rows in latencies for row in robot_rows]
    table = np.asarray(rows, dtype=np.float64).reshape(-1, 6)
    every, in_server, engine = table[:, 0], table[:, 1], table[:, 2]
    after_update = table[:, 4] > 0
    slowest = every >= np.percentile(every, 99) if every.size else np.zeros(0, dtype=bool)
    scans_sent = sum(1 for m in messages if m[2]) * n_robots

    def ms(values, q):
        return round(1000 * float(np.percentile(values, q)), 1) if values.size else None

    return {
        "robots": n_robots,
        "duration_s": round(duration, 1),
        "scans_sent": scans_sent,
        "poses_received": int(every.size),
        "dropped": int(sum(s["scans_dropped"] for s in stats)),
        "odometry_dropped": int(sum(s["odometry_rate_limited"] for s in stats)),
        "scans_rate_limited": int(sum(s["scans_rate_limited"] for s in stats)),
        "updates_answered_before_running": int(table[:, 3].sum()),
        # Background updates: scans tracked while their robot's update ran, and scans whose
        # update fell due while one still ran (it came later: fewer updates, not a longer wait).
        "scans_tracked_beside_update": int((table[:, 5] == 1).sum()),
        "scans_update_postponed": int((table[:, 5] == 2).sum()),
        "p50_ms": ms(every, 50),
        "p99_ms": ms(every, 99),
        "max_ms": round(1000 * float(every.max()), 1) if every.size else None,
        # Where the p99 comes from: the replies right after an update scan (they may wait for
        # their own robot's update) against all the others (they wait only for the CPU).
        "replies_after_update": int(after_update.sum()),
        "after_update_p50_ms": ms(every[after_update], 50),
        "after_update_p99_ms": ms(every[after_update], 99),
        "other_p99_ms": ms(every[~after_update], 99),
        "slowest_1pct": int(slowest.sum()),
        "slowest_1pct_after_update": int(after_update[slowest].sum()),
        "in_server_p50_ms": ms(in_server, 50),
        "in_server_p99_ms": ms(in_server, 99),
        "engine_p50_ms": ms(engine, 50),
        "engine_p99_ms": ms(engine, 99),
        "viewer_kib_per_s": round(counter["bytes"] / 1024 / duration, 1),
        "viewer_messages_per_s": round(counter["messages"] / duration, 1),
    }


def start_server(
    data_dir: Path,
    port: int,
    queue_size: int,
    switch_interval_s: float | None = None,
    backend_env: dict[str, str] | None = None,
) -> subprocess.Popen:
    env = dict(os.environ, SLAM_QUEUE_SIZE=str(queue_size), SLAM_CHECKPOINT_INTERVAL_S="0")
    env.update(backend_env or {})
    env.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".venv" / "numba-cache"))
    boot = "from server.cli import main; main()"
    if switch_interval_s is not None:  # experiment: the GIL hand-over interval (default 5 ms)
        boot = f"import sys; sys.setswitchinterval({switch_interval_s}); {boot}"
    command = [sys.executable, "-c", boot, "serve",
               "--port", str(port), "--data-dir", str(data_dir), "--no-viser",
               "--log-level", "warning"]  # fmt: skip
    process = subprocess.Popen(command, env=env, cwd=ROOT, stdout=subprocess.DEVNULL)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"http://127.0.0.1:{port}/readyz", timeout=2).status_code == 200:
                return process
        except httpx.HTTPError:
            pass
        time.sleep(0.5)
    process.kill()
    raise RuntimeError("server did not become ready")


@contextlib.contextmanager
def _sampling(cluster, period_s: float = 0.25):
    """Sample the Ray cluster's CPU in a thread (its actor workers come and go)."""
    stop = threading.Event()

    def loop() -> None:
        while not stop.wait(period_s):
            cluster.sample_cpu()

    cluster.sample_cpu()
    thread = threading.Thread(target=loop, name="cluster-cpu", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, nargs="+", default=[1, 2, 4, 8])
    parser.add_argument("--duration", type=float, default=20.0, help="seconds of driving per N")
    parser.add_argument("--particles", type=int, default=30)
    parser.add_argument(
        "--config",
        default="{}",
        help="JSON EngineConfig overrides of every session (--particles sets filter.particles)",
    )
    parser.add_argument("--scan-hz", type=float, default=10.0)
    parser.add_argument("--odom-hz", type=float, default=50.0)
    parser.add_argument("--imu", action="store_true", help="also send the 100 Hz IMU")
    parser.add_argument("--queue-size", type=int, default=32)
    parser.add_argument("--profile", type=Path, help="sample the server with py-spy into DIR")
    parser.add_argument(
        "--no-defer",
        action="store_true",
        help="the server's replies wait for filter updates (setting defer_filter_updates off)",
    )
    parser.add_argument(
        "--stagger",
        type=float,
        default=0.0,
        help="robot i starts i x STAGGER / N s after robot 0 (default 0: all in step, so "
        "that their filter updates coincide)",
    )
    parser.add_argument(
        "--no-background",
        action="store_true",
        help="deferred updates run before the robot's next message, not beside its next scans "
        "(setting background_filter_updates off)",
    )
    parser.add_argument(
        "--update-nice",
        type=int,
        help="the server's setting filter_update_nice (background updates' CPU priority)",
    )
    parser.add_argument(
        "--switch-interval",
        type=float,
        help="the server's sys.setswitchinterval, s (Python's default 0.005)",
    )
    parser.add_argument("--backend", choices=["inprocess", "ray"], default="inprocess")
    parser.add_argument("--ray-nodes", type=int, default=2, help="nodes of 1 CPU (--backend ray)")
    parser.add_argument("--ray-session-cpus", type=float, default=0.25)
    args = parser.parse_args()
    # The server and the Ray nodes share one kernel cache.
    os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".venv" / "numba-cache"))
    if args.no_defer:
        os.environ["SLAM_DEFER_FILTER_UPDATES"] = "false"  # start_server passes os.environ on
    if args.no_background:
        os.environ["SLAM_BACKGROUND_FILTER_UPDATES"] = "false"
    if args.update_nice is not None:
        os.environ["SLAM_FILTER_UPDATE_NICE"] = str(args.update_nice)
    messages, laser = simulate(args.duration, args.scan_hz, args.odom_hz, args.imu)
    best = 0
    with tempfile.TemporaryDirectory() as data_dir, contextlib.ExitStack() as stack:
        cluster, backend_env = None, {}
        if args.backend == "ray":
            from tests.ray_cluster import ray_cluster  # Ray only for this backend

            cluster = stack.enter_context(ray_cluster(n_nodes=args.ray_nodes))
            backend_env = {"SLAM_BACKEND": "ray", "SLAM_RAY_ADDRESS": cluster.address,
                           "SLAM_RAY_SESSION_CPUS": str(args.ray_session_cpus)}  # fmt: skip
        port = free_port()
        process = start_server(
            Path(data_dir), port, args.queue_size, args.switch_interval, backend_env
        )
        try:
            if cluster is not None:
                stack.enter_context(_sampling(cluster))
            for n_robots in args.robots:
                cluster0 = cluster.cpu_seconds() if cluster else 0.0
                cpu0, wall0 = proc_cpu_seconds(process.pid), time.perf_counter()
                sched0, client0 = proc_schedstat(process.pid), time.process_time()
                profilers = []
                if args.profile is not None:
                    args.profile.mkdir(parents=True, exist_ok=True)
                    profilers = start_profilers(process.pid, args.duration, args.profile, n_robots)
                result = asyncio.run(
                    run_load(
                        f"http://127.0.0.1:{port}",
                        n_robots,
                        args.particles,
                        messages,
                        laser,
                        args.stagger,
                        json.loads(args.config),
                    )  # fmt: skip
                )
                wall = time.perf_counter() - wall0
                for kind, path, profiler in profilers:
                    profiler.wait(60)
                    result |= summarize_profile(kind, path, args.duration)
                cores = (proc_cpu_seconds(process.pid) - cpu0) / wall
                result["server_cpu_percent"] = round(100 * cores, 1)
                if cluster is not None:
                    cluster.sample_cpu()
                    cluster_cores = (cluster.cpu_seconds() - cluster0) / wall
                    result["cluster_cpu_percent"] = round(100 * cluster_cores, 1)
                    result["backend"] = f"ray ({args.ray_nodes} nodes x 1 CPU)"
                    cores += cluster_cores
                result["robots_per_core"] = round(n_robots / cores, 1) if cores > 0 else None
                # Server threads that were runnable but had no CPU, on average over the run.
                waited = proc_schedstat(process.pid)[1] - sched0[1]
                result["server_threads_waiting_for_cpu"] = round(waited / wall, 2)
                result["client_cpu_percent"] = round(
                    100 * (time.process_time() - client0) / wall, 1
                )
                result["loadavg_1m"] = round(os.getloadavg()[0], 2)
                result["server_rss_mib"] = round(proc_rss_mib(process.pid), 1)
                result["particles"] = args.particles
                result["stagger_s"] = args.stagger
                ok = result["dropped"] == result["odometry_dropped"] == 0
                ok = ok and (result["p99_ms"] or 1e9) < 1000 * P99_LIMIT_S
                ok = ok and result["poses_received"] == result["scans_sent"]
                result["sustained"] = ok
                print(json.dumps(result), flush=True)
                if ok:
                    best = max(best, n_robots)
        finally:
            process.terminate()
            process.wait(30)
    print(json.dumps({"largest_sustained_robots": best, "criterion": "0 drops, p99 < 100 ms",
                      "backend": args.backend}))  # fmt: skip


if __name__ == "__main__":
    main()
