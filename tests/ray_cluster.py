"""A real Ray cluster on loopback: a head and worker nodes, each ``ray start`` in its own process.

    with ray_cluster(n_nodes=2, cpus_per_node=1) as cluster:
        cluster.address          # "127.0.0.1:PORT", for SLAM_RAY_ADDRESS
        cluster.kill_node(1)     # SIGKILL the second node's process group (its raylet and all)

Every node runs in a process group of its own, so that one node can die alone; at the end every
process of every node is killed (actor workers, which Ray starts in groups of their own, too),
even when the block raised. The nodes import this checkout (``PYTHONPATH``) and share the
caller's ``NUMBA_CACHE_DIR``, so an actor loads the kernels the server compiled.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import ray

ROOT = Path(__file__).resolve().parents[1]
RAY = str(Path(sys.executable).with_name("ray"))
START_TIMEOUT_S = 60.0
HEALTH_CHECK = {"RAY_health_check_period_ms": "500", "RAY_health_check_failure_threshold": "4"}
"""The head notices a dead node in about 2 s (Ray's default is about 15 s)."""
NO_AUTH = {"RAY_AUTH_MODE": "disabled"}
"""A loopback cluster without Ray's token auth: said explicitly, since with the mode unset a
``~/.ray/auth_token`` left by any earlier local cluster turns it on for some processes only."""


@dataclass
class RayCluster:
    address: str
    temp_dir: Path
    groups: list[int] = field(default_factory=list)
    """Process group of each node (index 0 = the head)."""
    _cpu_ticks: dict[int, int] = field(default_factory=dict)

    def sample_cpu(self) -> None:
        """Note the CPU time of every process of the cluster now (call it every fraction of a
        second: an actor worker that ends takes its CPU time with it)."""
        table = _processes()
        for pid in _members(self.groups, table):
            self._cpu_ticks[pid] = sum(int(v) for v in table[pid][11:13])

    def cpu_seconds(self) -> float:
        """CPU seconds of the cluster's processes up to the last :meth:`sample_cpu`."""
        return sum(self._cpu_ticks.values()) / os.sysconf("SC_CLK_TCK")

    def kill_node(self, index: int) -> None:
        """Kill node ``index`` at once, as a machine that loses power: SIGKILL to its raylet and
        every process of the node, its actor workers included (no ``ray stop``)."""
        _kill_groups_and_children([self.groups[index]])


def _node_env() -> dict[str, str]:
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)
    return dict(os.environ, PYTHONPATH=path, RAY_USAGE_STATS_ENABLED="0", **HEALTH_CHECK, **NO_AUTH)


def _distinct_free_ports(count: int, taken: Sequence[str] = ()) -> list[int]:
    """``count`` free loopback ports, all different and none among ``taken``'s numbers.

    The sockets stay bound until all are picked: two ``free_port()`` calls in a row may return
    the same port, and ``ray start`` refuses two components on one port.
    """
    busy = {int(a) for a in taken if a.isdigit()}
    with contextlib.ExitStack() as stack:
        ports: list[int] = []
        while len(ports) < count:
            sock = stack.enter_context(socket.socket(socket.AF_INET, socket.SOCK_STREAM))
            sock.bind(("127.0.0.1", 0))
            port = int(sock.getsockname()[1])
            if port not in busy:
                ports.append(port)
        return ports


def _start_node(arguments: list[str], env: dict[str, str]) -> int:
    """``ray start`` in a new session (process group); its group id once the node is up."""
    agent, metrics = _distinct_free_ports(2, taken=arguments)
    command = [RAY, "start", "--num-cpus", "1", "--node-ip-address", "127.0.0.1",
               "--disable-usage-stats", "--dashboard-agent-listen-port", str(agent),
               "--metrics-export-port", str(metrics), *arguments]  # fmt: skip
    process = subprocess.Popen(
        command, env=env, cwd=ROOT, start_new_session=True,
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        _, errors = process.communicate(timeout=START_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        raise RuntimeError("ray start did not finish") from None
    if process.returncode != 0:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
        raise RuntimeError(f"ray start failed: {errors[-2000:]}")
    return process.pid


def _processes() -> dict[int, list[str]]:
    """Every process's /proc stat fields after the command name, by pid (ppid is [1], the
    process group [2], utime..cstime [11:15] in clock ticks)."""
    table = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        with contextlib.suppress(OSError, IndexError, ValueError):
            table[int(entry.name)] = (entry / "stat").read_text().rsplit(")", 1)[1].split()
    return table


def _members(groups: list[int], table: dict[int, list[str]]) -> set[int]:
    """The processes of ``groups`` and all their descendants (actor workers have own groups)."""
    members = {pid for pid, fields in table.items() if int(fields[2]) in groups}
    while True:
        children = {pid for pid, fields in table.items() if int(fields[1]) in members} - members
        if not children:
            return members
        members |= children


def _kill_groups_and_children(groups: list[int]) -> None:
    """SIGKILL the groups and every descendant of their processes (actor workers included)."""
    for pid in _members(groups, _processes()):
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.kill(pid, signal.SIGKILL)


@contextlib.contextmanager
def ray_cluster(n_nodes: int = 2) -> Iterator[RayCluster]:
    """A head plus ``n_nodes - 1`` worker nodes of 1 CPU each; the worker nodes have a custom
    resource ``node_<i>`` so that work can be pinned to them."""
    # Ray puts unix sockets under its temp dir: keep the path short (108-byte limit).
    temp_dir = Path(tempfile.mkdtemp(prefix="ray-", dir="/tmp"))
    saved_mode = os.environ.get("RAY_AUTH_MODE")
    os.environ.update(NO_AUTH)  # this process's drivers (ray.init) too
    env = _node_env()
    port, dashboard = _distinct_free_ports(2)
    cluster = RayCluster(f"127.0.0.1:{port}", temp_dir)
    try:
        head = ["--head", "--port", str(port), "--temp-dir", str(temp_dir),
                "--include-dashboard", "false", "--dashboard-port", str(dashboard),
                ]  # fmt: skip
        cluster.groups.append(_start_node(head, env))
        for index in range(1, n_nodes):
            worker = ["--address", cluster.address, "--resources", f'{{"node_{index}": 1}}']
            cluster.groups.append(_start_node(worker, env))
        yield cluster
    finally:
        _kill_groups_and_children(cluster.groups)
        time.sleep(0.5)  # workers that saw their raylet go exit by themselves; then the rest
        _kill_groups_and_children(cluster.groups)
        shutil.rmtree(temp_dir, ignore_errors=True)
        if saved_mode is None:
            os.environ.pop("RAY_AUTH_MODE", None)
        else:
            os.environ["RAY_AUTH_MODE"] = saved_mode


def wait_for_nodes(n_nodes: int) -> None:
    """Wait until this process's Ray connection (``ray.init``) sees ``n_nodes`` live nodes."""
    deadline = time.monotonic() + START_TIMEOUT_S
    while sum(node["Alive"] for node in ray.nodes()) < n_nodes:
        if time.monotonic() > deadline:
            raise RuntimeError(f"the Ray cluster has not got {n_nodes} live nodes")
        time.sleep(0.1)


def square_and_pid(job: int) -> tuple[int, int]:
    """A task for fan-out tests: the job's square and the process that computed it."""
    return job * job, os.getpid()
