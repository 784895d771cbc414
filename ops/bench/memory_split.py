"""Where the resident memory of one real-log replay goes (issue 17): RSS at each stage.

Usage (from the repository root)::

    NUMBA_CACHE_DIR=.venv/numba-cache .venv/bin/python ops/bench/memory_split.py \\
        [--log freiburg-campus] [--particles 30] [--every 500] [--config '{...}']

tracemalloc does not see what numba's runtime, LLVM and numpy's C code allocate, so this reads
the kernel's figures: ``VmRSS`` and ``VmHWM`` (the peak) of ``/proc/self/status`` and the
anonymous and file-backed parts of ``/proc/self/smaps_rollup``, after each stage: the bare
interpreter, numpy, numba, the engine's modules, building the engine, drifting the log (as
``real_logs.py`` does, in the same process), the first scans (numba kernels loaded from the
cache or compiled), every ``--every`` scans of the replay, and the end. At each replay point it
also prints the map's own account (:meth:`TiledMapSet.memory_breakdown`) and the Python heap
(tracemalloc, when ``--tracemalloc``). The numba kernels are counted as loaded from the cache or
compiled (numba's ``NUMBA_DEBUG_CACHE`` messages are not needed: a dispatcher whose
``stats.cache_hits`` is empty compiled).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

_T0 = time.perf_counter()


def _status() -> dict[str, float]:
    """VmRSS, VmHWM (MiB) and the anonymous / file-backed resident parts (MiB)."""
    values: dict[str, float] = {}
    with open("/proc/self/status", encoding="ascii") as stream:
        for line in stream:
            key, _, rest = line.partition(":")
            if key in ("VmRSS", "VmHWM", "RssAnon", "RssFile"):
                values[key] = int(rest.split()[0]) / 1024
    return values


def _row(stage: str, extra: str = "") -> None:
    s = _status()
    print(
        f"| {stage} | {time.perf_counter() - _T0:.1f} | {s['VmRSS']:.1f} | {s['VmHWM']:.1f} | "
        f"{s['RssAnon']:.1f} | {s['RssFile']:.1f} | {extra} |",
        flush=True,
    )


def _numba_kernels() -> tuple[int, int, int]:
    """(dispatchers with a signature, of which loaded from the cache, compiled) in sys.modules."""
    from numba.core.registry import CPUDispatcher

    seen: set[int] = set()
    used = hits = compiled = 0
    for module in list(sys.modules.values()):
        name = getattr(module, "__name__", "") or ""
        if not name.startswith(("slamcore", "ops")):
            continue
        for value in list(vars(module).values()):
            if not isinstance(value, CPUDispatcher) or id(value) in seen:
                continue
            seen.add(id(value))
            if not value.signatures:
                continue
            used += 1
            if value.stats.cache_hits:
                hits += 1
            else:
                compiled += 1
    return used, hits, compiled


def _largest_mappings(count: int = 12) -> list[tuple[float, str]]:
    """The ``count`` mappings of ``/proc/self/smaps`` with the most resident memory (MiB, name)."""
    rows: list[tuple[float, str]] = []
    name = ""
    with open("/proc/self/smaps", encoding="utf-8", errors="replace") as stream:
        for line in stream:
            fields = line.split()
            if fields and "-" in fields[0] and len(fields) >= 5 and not fields[0].endswith(":"):
                name = f"{fields[5] if len(fields) > 5 else '[anon]'} ({fields[0]})"
            elif fields and fields[0] == "Rss:":
                rows.append((int(fields[1]) / 1024, name))
    return sorted(rows, reverse=True)[:count]


def _runtime_stages() -> None:
    """What starting numba's runtime costs, step by step (``--runtime``), then exit."""
    from numba.core.registry import cpu_target
    from numba.core.runtime import rtsys

    context = cpu_target.target_context
    _row("numba target context")
    rtsys.initialize(context)
    _row("numba NRT initialized", "LLVM compiles the NRT module")
    context.refresh()
    _row("numba registries loaded", f"{len(sys.modules)} modules; done before any cache load")
    from slamcore._memory import release_code_pages

    released = release_code_pages()
    _row("LLVM code pages released", f"{released:.1f} MiB")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--log", default="freiburg-campus")
    parser.add_argument("--particles", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--every", type=int, default=1000, help="scans between replay rows")
    parser.add_argument("--config", default="{}", help="JSON overrides of EngineConfig")
    parser.add_argument("--smaps", action="store_true", help="the largest mappings at the end")
    parser.add_argument("--tracemalloc", action="store_true", help="also the Python heap")
    parser.add_argument(
        "--glibc-default", action="store_true", help="leave glibc's malloc thresholds adaptive"
    )
    parser.add_argument("--runtime", action="store_true", help="numba's start-up stages only")
    parser.add_argument(
        "--keep-code", action="store_true", help="keep LLVM's code pages resident (no release)"
    )
    args = parser.parse_args()
    print("| stage | t [s] | RSS [MiB] | peak [MiB] | anon [MiB] | file [MiB] | notes |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    _row("interpreter")
    if not args.glibc_default:
        from slamcore._memory import pin_malloc_thresholds

        pin_malloc_thresholds()
    import numpy as np

    _row("numpy imported")
    import numba  # noqa: F401

    _row("numba imported")
    if args.runtime:
        _runtime_stages()
        return
    import tempfile
    from pathlib import Path

    from ops.bench.real_logs import LOGS
    from slamcore.datasets import datasets_dir
    from slamcore.engine.build import build_engine
    from slamcore.engine.config import EngineConfig
    from slamcore.engine.replay import laser_spec_from_log, replay_log
    from slamcore.io.perturb import OdometryDrift, perturb_log

    _row("engine modules imported", f"{len(sys.modules)} modules")
    if args.tracemalloc:
        import tracemalloc

        tracemalloc.start()
    root = datasets_dir()
    if root is None:
        raise SystemExit("datasets not found (set SLAM_DATASETS)")
    source, drift = LOGS[args.log]
    overrides = json.loads(args.config)
    config = EngineConfig().with_overrides(
        {**overrides, "filter": {**overrides.get("filter", {}), "particles": args.particles}}
    )
    with tempfile.TemporaryDirectory() as tmp:
        log = root / source
        if drift:
            log = Path(tmp) / f"{args.log}-perturbed.log"
            perturb_log(root / source, log, OdometryDrift(), args.seed + 1)
            _row("log drifted (slam perturb)", f"{log.stat().st_size / 2**20:.0f} MiB of text")
        engine = build_engine(config, laser_spec_from_log(log), args.seed)
        _row("engine built", "map pool reserved, untouched")

        def on_scan(_scan, _estimate, count=[0]) -> None:  # noqa: B006 - a counter
            count[0] += 1
            n = count[0]
            if n in (1, 5) or n % args.every == 0:
                used, hits, compiled = _numba_kernels()
                mem = engine.maps.memory_breakdown()
                live = mem["shared_bytes"] + mem["exclusive_bytes_per_particle"] * args.particles
                note = (
                    f"kernels {used} ({hits} cached, {compiled} compiled); map "
                    f"{mem['total_bytes'] / 2**20:.0f} MiB (live {live / 2**20:.0f}, shared "
                    f"{mem['shared_bytes'] / 2**20:.0f}, per particle "
                    f"{mem['exclusive_bytes_per_particle'] / 2**20:.1f}, tables "
                    f"{mem['table_bytes'] / 2**20:.1f})"
                )
                if args.tracemalloc:
                    current, peak = tracemalloc.get_traced_memory()
                    note += f"; Python heap {current / 2**20:.0f} (peak {peak / 2**20:.0f}) MiB"
                _row(f"scan {n}", note)

        stats = replay_log(engine, log, on_scan=on_scan, release_code=not args.keep_code)
        _row("replay done", f"{stats.scans} scans, {stats.updates} updates")
    trajectory = engine.trajectory()
    _row("trajectory", f"{trajectory.shape[0]} poses, {np.asarray(trajectory).nbytes} bytes")
    if args.smaps:
        for rss, name in _largest_mappings():
            print(f"    {rss:8.1f} MiB  {name}")


if __name__ == "__main__":
    main()
