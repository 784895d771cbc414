"""``slam replay`` (run the engine on a log) and ``slam config`` (engine configuration)."""

from __future__ import annotations

import gzip
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.table import Table

from slamcore._memory import pin_malloc_thresholds, process_memory
from slamcore.cli.common import (
    DEFAULT_BASE,
    DEFAULT_IMU,
    DEFAULT_ODOM,
    DEFAULT_SCAN,
    BagOut,
    BaseFrame,
    ImuTopic,
    OdomTopic,
    ScanTopic,
    console,
    fail,
    friendly_errors,
    progress_bar,
)
from slamcore.engine.build import build_engine
from slamcore.engine.config import EngineConfig, defaults_yaml
from slamcore.engine.replay import laser_spec_from_log, replay_log
from slamcore.eval.ate import ate
from slamcore.eval.relations import score_relations
from slamcore.grid import save_png, save_ros_map
from slamcore.io import load_trajectory
from slamcore.io.bags import BagTopics, is_bag
from slamcore.io.tum import write_tum

if TYPE_CHECKING:
    from slamcore.io.rosbag_writer import BagWriter


def register(app: typer.Typer) -> None:
    """Add this module's commands to ``app``."""
    app.command("replay")(replay)
    app.command("config")(config)


@friendly_errors
def replay(
    log: Annotated[
        Path,
        typer.Argument(
            help="CARMEN log, or ROS bag (.bag, .db3, .mcap or a ROS 2 bag folder)", exists=True
        ),
    ],
    particles: Annotated[int | None, typer.Option(help="number of particles")] = None,
    config_file: Annotated[
        Path | None, typer.Option("--config", help="engine configuration YAML", exists=True)
    ] = None,
    out_map: Annotated[
        Path | None, typer.Option(help="write the map: NAME.yaml + NAME.pgm + NAME.png")
    ] = None,
    out_traj: Annotated[
        Path | None, typer.Option(help="write the best particle's trajectory (TUM)")
    ] = None,
    relations: Annotated[
        Path | None, typer.Option(help="relations file to score against", exists=True)
    ] = None,
    offset: Annotated[float, typer.Option(help="seconds subtracted from relation stamps")] = 0.0,
    tol: Annotated[float, typer.Option(help="relation stamp matching tolerance, s")] = 0.0,
    gt: Annotated[
        Path | None,
        typer.Option(help="ground truth for ATE: a TUM file or a CARMEN log", exists=True),
    ] = None,
    seed: Annotated[int, typer.Option(help="random seed of the filter")] = 0,
    max_scans: Annotated[int | None, typer.Option(help="stop after this many scans")] = None,
    scan_topic: ScanTopic = DEFAULT_SCAN,
    odom_topic: OdomTopic = DEFAULT_ODOM,
    imu_topic: ImuTopic = DEFAULT_IMU,
    base_frame: BaseFrame = DEFAULT_BASE,
    bag_out: BagOut = None,
) -> None:
    """Run the SLAM engine on a log (odometry fields only) and write map and trajectory."""
    pin_malloc_thresholds()  # freed tile tables go back to the kernel (slamcore._memory)
    if log.is_dir() and not is_bag(log):
        fail(f"{log}: a folder, and not a ROS 2 bag (no metadata.yaml)")
    cfg = EngineConfig.from_yaml(config_file) if config_file else EngineConfig()
    if particles is not None:
        cfg = cfg.with_overrides({"filter": {"particles": particles}})
    topics = BagTopics(scan_topic, odom_topic, imu_topic, base_frame)
    laser = laser_spec_from_log(log, topics=topics)
    engine = build_engine(cfg, laser, seed)
    total = _count_scans(log, topics)
    if max_scans is not None:
        total = min(total, max_scans)
    writer = None
    if bag_out is not None:
        from slamcore.io.rosbag_writer import BagWriter  # rosbags costs 8 MB of RSS: only for bags

        writer = BagWriter(bag_out, topics)
    with progress_bar() as bar:
        task = bar.add_task("replay", total=total, rate="")
        state = {"n": 0}

        def on_scan(scan, estimate) -> None:
            state["n"] += 1
            elapsed = bar.tasks[task].elapsed or 0.0
            rate = f"{state['n'] / elapsed:6.1f} scans/s" if elapsed > 0 else ""
            bar.update(task, advance=1, rate=rate)
            if writer is not None:
                writer.write_pose(scan.timestamp, estimate.pose)

        try:
            stats = replay_log(
                engine,
                log,
                on_scan=on_scan,
                max_scans=max_scans,
                topics=topics,
                on_message=None if writer is None else _copier(writer, laser),
            )
            if writer is not None and stats.last_scan_time is not None:
                grid = engine.occupancy_grid()
                origin = (*grid.origin, grid.origin_yaw)
                writer.write_map(stats.last_scan_time, grid.to_ros(), grid.resolution, origin)
        finally:
            if writer is not None:
                writer.close()
    if stats.scans == 0:
        fail(f"{log}: no laser scans in the log")
    trajectory = engine.trajectory()
    _print_run(stats, engine)
    if writer is not None:
        console.print(f"bag: {bag_out} ({writer.messages_written} messages)")
    if out_map is not None:
        _write_map(engine.occupancy_grid(), out_map)
    if out_traj is not None:
        write_tum(out_traj, trajectory, comments=[f"slam replay {log.name} seed {seed}"])
        console.print(f"trajectory: {out_traj} ({trajectory.shape[0]} poses)")
    if relations is not None:
        _print_relations(trajectory, relations, offset, tol)
    if gt is not None:
        _print_ate(trajectory, gt)


def config(
    defaults: Annotated[
        bool, typer.Option("--defaults", help="print the default configuration")
    ] = False,
    file: Annotated[
        Path | None, typer.Option("--file", help="print this file merged over the defaults")
    ] = None,
) -> None:
    """Print the engine configuration as YAML (every field with its unit)."""
    if not defaults and file is None:
        fail("give --defaults or --file FILE")
    cfg = EngineConfig.from_yaml(file) if file is not None else EngineConfig()
    typer.echo(defaults_yaml(cfg), nl=False)


def _copier(writer: BagWriter, laser):
    """``on_message`` of a replay that copies the input into the bag, the laser mount first."""
    state = {"mounted": False}

    def copy(message) -> None:
        if not state["mounted"] and laser is not None:
            writer.write_laser_mount(laser.mount, message.timestamp)
            state["mounted"] = True
        writer.write_message(message)

    return copy


def _count_scans(log: Path, topics: BagTopics) -> int:
    if is_bag(log):
        from slamcore.io.rosbag import BagReader  # rosbags costs 8 MB of RSS: only for bags

        return BagReader(log, topics).topics[topics.scan][1]
    prefixes = ("FLASER", "RLASER", "RAWLASER", "ROBOTLASER")
    opener = gzip.open if log.suffix == ".gz" else open
    with opener(log, "rt", encoding="utf-8", errors="replace") as handle:
        return sum(1 for line in handle if line.startswith(prefixes))


def _print_run(stats, engine) -> None:
    table = Table(title="replay")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    rate = stats.scans / stats.wall_s if stats.wall_s > 0 else float("nan")
    realtime = stats.log_duration_s / stats.wall_s if stats.wall_s > 0 else float("nan")
    memory = engine.maps.memory_breakdown()
    rows = [
        ("particles", f"{engine.config.filter.particles}"),
        ("scans / filter updates", f"{stats.scans} / {stats.updates}"),
        ("resamplings", f"{engine.n_resamples}"),
        ("wall time", f"{stats.wall_s:.2f} s"),
        ("scans per second", f"{rate:.1f}"),
        ("real-time factor", f"{realtime:.1f}x"),
        ("update p50 / p99", f"{stats.percentile_ms('update', 50):.1f} / "
         f"{stats.percentile_ms('update', 99):.1f} ms"),
        ("tracking p50 / p99", f"{stats.percentile_ms('tracking', 50):.2f} / "
         f"{stats.percentile_ms('tracking', 99):.2f} ms"),
        ("map memory (high water)", f"{engine.maps.memory_bytes() / 2**20:.1f} MiB"),
        ("map tiles shared / per particle",
         f"{memory['shared_bytes'] / 2**20:.1f} / "
         f"{memory['exclusive_bytes_per_particle'] / 2**20:.2f} MiB"),
    ]  # fmt: skip
    process = process_memory()
    if process:
        rows.append(("process RSS peak / now", f"{process['peak']:.0f} / {process['rss']:.0f} MiB"))
    if engine.loop_closing is not None:
        loops = engine.loop_closing.diagnostics()
        rows.append(
            ("loop closures / corrections", f"{loops['closures']} / {loops['corrections']}")
        )
        rows.append(("pose graph", f"{loops['nodes']} nodes, "
                     f"{engine.loop_closing.memory_bytes() / 2**20:.1f} MiB"))  # fmt: skip
    for name, value in rows:
        table.add_row(name, value)
    console.print(table)


def _write_map(grid, out_map: Path) -> None:
    yaml_path = out_map if out_map.suffix == ".yaml" else out_map.with_suffix(".yaml")
    save_ros_map(grid, yaml_path)
    save_png(grid, yaml_path.with_suffix(".png"), crop=True)
    console.print(f"map: {yaml_path} (+ .pgm, .png), {grid.width} x {grid.height} cells")


def _print_relations(trajectory, relations: Path, offset: float, tol: float) -> None:
    result = score_relations(trajectory, relations, offset=offset, tolerance=tol)
    table = Table(title=f"relations ({result.n_matched} of {result.n_total} matched)")
    for column in ("error", "mean", "std"):
        table.add_column(column, justify="right")
    table.add_row("translation [m]", f"{result.trans_mean:.4f}", f"{result.trans_std:.4f}")
    table.add_row(
        "translation^2 [m^2]", f"{result.trans_sq_mean:.5f}", f"{result.trans_sq_std:.5f}"
    )
    table.add_row("rotation [deg]", f"{result.rot_mean_deg:.3f}", f"{result.rot_std_deg:.3f}")
    table.add_row("rotation^2 [deg^2]", f"{result.rot_sq_mean:.3f}", f"{result.rot_sq_std:.3f}")
    console.print(table)


def _print_ate(trajectory, gt: Path) -> None:
    result = ate(trajectory, load_trajectory(gt))
    table = Table(title=f"ATE after SE(2) alignment ({result.n_matched} poses matched)")
    for column in ("error", "rmse", "mean", "median", "std", "max"):
        table.add_column(column, justify="right")
    for name, stats in (
        ("translation [m]", result.translation),
        ("rotation [deg]", result.rotation_deg),
    ):
        table.add_row(
            name, *(f"{getattr(stats, k):.4f}" for k in ("rmse", "mean", "median", "std", "max"))
        )
    console.print(table)
