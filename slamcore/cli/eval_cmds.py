"""``slam eval TRAJ (--relations R [--offset S --tol S] | --gt GT) [--align]``."""

from __future__ import annotations

from pathlib import Path

import typer

from slamcore.cli.common import console, fail, friendly_errors
from slamcore.eval.ate import ate, rpe
from slamcore.eval.map_error import map_error
from slamcore.eval.relations import score_relations
from slamcore.eval.report import map_error_table, relations_table, trajectory_table
from slamcore.grid.mapio import load_ros_map_data
from slamcore.io import load_trajectory


def evaluate(
    trajectory: Path = typer.Argument(
        ..., help="Estimated trajectory: a TUM file, or a CARMEN log (its scans' poses)."
    ),
    relations: Path | None = typer.Option(
        None, "--relations", help="Relations file (Kuemmerle et al. 2009)."
    ),
    offset: float = typer.Option(
        0.0, "--offset", help="Seconds subtracted from relation stamps (FR079: 1211.40)."
    ),
    tol: float = typer.Option(
        0.0, "--tol", help="Match a relation end to the nearest pose within this many seconds."
    ),
    gt: Path | None = typer.Option(
        None, "--gt", help="Ground-truth trajectory (TUM or CARMEN log) for ATE and RPE."
    ),
    align: bool = typer.Option(False, "--align", help="SE(2)-align the estimate before ATE."),
    max_dt: float = typer.Option(
        0.02, "--max-dt", help="Largest time difference [s] when associating poses with --gt."
    ),
    delta: int = typer.Option(1, "--delta", help="RPE pose spacing, in associated poses."),
    pose: str = typer.Option(
        "logged",
        "--pose",
        help="For a CARMEN log: 'logged' (FLASER x y theta) or 'odom' (odom_* fields).",
    ),
) -> None:
    """Score a trajectory with the relations metric and/or ATE and RPE against ground truth."""
    if relations is None and gt is None:
        fail("give --relations R or --gt GT (or both)")
    if pose not in ("logged", "odom"):
        fail(f"--pose must be 'logged' or 'odom', not {pose!r}")
    if tol < 0 or max_dt < 0:
        fail("--tol and --max-dt must be >= 0")
    estimate = load_trajectory(trajectory, pose)  # type: ignore[arg-type]
    if estimate.shape[0] == 0:
        fail(f"{trajectory}: no poses found")
    console.print(f"{trajectory.name}: {estimate.shape[0]} poses", highlight=False)
    if relations is not None:
        result = score_relations(estimate, relations, offset=offset, tolerance=tol)
        if result.n_matched == 0:
            fail(
                f"none of the {result.n_total} relations matched poses of {trajectory.name} "
                f"(check --offset and --tol)"
            )
        console.print(relations_table(result))
    if gt is not None:
        reference = load_trajectory(gt, "logged")
        stats = ate(estimate, reference, align=align, max_dt=max_dt)
        if stats.n_matched == 0:
            fail(f"no pose of {trajectory.name} is within {max_dt} s of a pose of {gt.name}")
        console.print(trajectory_table(stats))
        console.print(trajectory_table(rpe(estimate, reference, delta=delta, max_dt=max_dt)))


def map_error_command(
    estimated: Path = typer.Argument(..., help="Estimated map: ROS map YAML (+ PGM/PNG)."),
    truth: Path = typer.Argument(..., help="True map: ROS map YAML, e.g. from `slam sim`."),
    tol: float | None = typer.Option(
        None, "--tol", help="Coverage tolerance [m] (default: twice the coarser resolution)."
    ),
) -> None:
    """Distance of the mapped obstacles to the true walls, and the share of walls mapped."""
    maps = []
    for path in (estimated, truth):
        data, metadata = load_ros_map_data(path)
        if abs(metadata.origin[2]) > 1e-12:
            fail(f"{path}: maps with a rotated origin (yaw {metadata.origin[2]}) are not supported")
        # ROS values: 100 occupied .. 0 free, -1 unknown; nav2's default occupied_thresh 0.65
        maps.append((data >= OCCUPIED_ROS_VALUE, metadata.resolution, metadata.origin[:2]))
    result = map_error(*maps[0], *maps[1], coverage_tolerance=tol)
    console.print(map_error_table(result, title=f"Map error of {estimated.name}"))


OCCUPIED_ROS_VALUE = 65
"""A cell with ROS occupancy at or above this value (of 100) counts as an obstacle."""


def register(app: typer.Typer) -> None:
    """Add ``eval`` and ``map-error`` to ``app``."""
    app.command("eval")(friendly_errors(evaluate))
    app.command("map-error")(friendly_errors(map_error_command))
