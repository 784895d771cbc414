"""``slam localize``: Monte Carlo localization of a log on a saved map; trajectory and score."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
import yaml
from rich.table import Table

from slamcore.cli.common import console, fail, friendly_errors, progress_bar
from slamcore.engine.adaptive_mcl import score_summary
from slamcore.engine.build import build_localizer
from slamcore.engine.config import LocalizationSessionConfig
from slamcore.engine.replay import laser_spec_from_log, replay_log
from slamcore.eval.ate import ate
from slamcore.grid import load_ros_map
from slamcore.io import load_trajectory
from slamcore.io.tum import write_tum
from slamcore.types import Pose2D


def register(app: typer.Typer) -> None:
    """Add this module's commands to ``app``."""
    app.command("localize")(localize)


def parse_pose(text: str) -> Pose2D:
    """``"x,y,theta"`` (m, m, rad) as a pose; ValueError naming ``--initial-pose`` otherwise."""
    parts = [p.strip() for p in text.split(",")]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise ValueError(f"--initial-pose: expected x,y,theta (three finite numbers), got {text!r}")
    return Pose2D(*values)


@friendly_errors
def localize(
    log: Annotated[
        Path, typer.Argument(help="CARMEN log to localize", exists=True, dir_okay=False)
    ],
    map_yaml: Annotated[
        Path, typer.Option("--map", help="ROS map_server YAML of the map", exists=True)
    ],
    initial_pose: Annotated[
        str | None,
        typer.Option(help="x,y,theta (m, m, rad) at the first scan; none = global localization"),
    ] = None,
    config_file: Annotated[
        Path | None,
        typer.Option("--config", help='YAML: {"localization": {...}} overrides', exists=True),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(help="write OUT.tum (trajectory) and OUT.scores.csv (default: LOG stem)"),
    ] = None,
    gt: Annotated[
        Path | None,
        typer.Option(help="ground truth for ATE: a TUM file or a CARMEN log", exists=True),
    ] = None,
    seed: Annotated[int, typer.Option(help="random seed of the filter")] = 0,
    max_scans: Annotated[int | None, typer.Option(help="stop after this many scans")] = None,
) -> None:
    """Localize a log (odometry fields) on a saved map: TUM trajectory and localization score."""
    pose = parse_pose(initial_pose) if initial_pose is not None else None
    overrides = {}
    if config_file is not None:
        overrides = yaml.safe_load(config_file.read_text()) or {}
    config = LocalizationSessionConfig.model_validate(overrides).localization
    grid = load_ros_map(map_yaml)
    localizer = build_localizer(grid, config, laser_spec_from_log(log), seed, initial_pose=pose)
    with progress_bar() as bar:
        task = bar.add_task("localize", total=max_scans, rate="")

        def on_scan(scan, estimate) -> None:
            score = estimate.diagnostics.get("localization_score", 0.0)
            bar.update(task, advance=1, rate=f"score {score:.2f}")

        stats = replay_log(localizer, log, on_scan=on_scan, max_scans=max_scans)
    if stats.scans == 0:
        fail(f"{log}: no laser scans in the log")
    trajectory, scores = localizer.trajectory(), localizer.scores()
    prefix = out if out is not None else Path(log.name.split(".")[0] + "-localized")
    tum = prefix.with_name(prefix.name + ".tum")
    write_tum(tum, trajectory, comments=[f"slam localize {log.name} on {map_yaml.name}"])
    csv = prefix.with_name(prefix.name + ".scores.csv")
    rows = np.column_stack((trajectory[:, 0], scores))
    np.savetxt(csv, rows, fmt=["%.6f", "%.4f"], delimiter=",", header="timestamp,score",
               comments="")  # fmt: skip
    _print_summary(stats, localizer, score_summary(scores))
    console.print(f"trajectory: {tum} ({trajectory.shape[0]} poses); scores: {csv}")
    if gt is not None:
        result = ate(trajectory, load_trajectory(gt))
        console.print(
            f"ATE after SE(2) alignment ({result.n_matched} poses): translation RMSE "
            f"{result.translation.rmse:.4f} m, rotation RMSE {result.rotation_deg.rmse:.3f} deg"
        )


def _print_summary(stats, localizer, summary: dict) -> None:
    table = Table(title="localize")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    rows = [
        ("scans / filter updates", f"{stats.scans} / {stats.updates}"),
        ("particles now", f"{localizer.poses.shape[0]}"),
        ("relocalizations", f"{localizer.n_relocalizations}"),
        ("score mean / p5 / min", f"{summary['score_mean']:.3f} / {summary['score_p5']:.3f} / "
         f"{summary['score_min']:.3f}"),
        ("scans with score > 0.8", f"{100 * summary['fraction_above_0_8']:.1f} %"),
        ("update p50 / p99", f"{stats.percentile_ms('update', 50):.1f} / "
         f"{stats.percentile_ms('update', 99):.1f} ms"),
        ("wall time", f"{stats.wall_s:.2f} s"),
    ]  # fmt: skip
    for name, value in rows:
        table.add_row(name, value)
    console.print(table)
