"""Rich tables of the evaluation results, for the command line and for reports."""

from __future__ import annotations

from rich.table import Table

from slamcore.eval.ate import TrajectoryStats
from slamcore.eval.map_error import MapErrorResult
from slamcore.eval.relations import RelationsResult

__all__ = ["relations_table", "trajectory_table", "map_error_table"]


def _num(value: float, digits: int = 4) -> str:
    return "nan" if value != value else f"{value:.{digits}f}"


def relations_table(result: RelationsResult, title: str = "Relations metric") -> Table:
    """Mean and std of absolute and squared translational (m) and rotational (deg) error."""
    caption = (
        f"{result.n_matched} of {result.n_total} relations matched "
        f"(offset {result.offset:g} s, tolerance {result.tolerance:g} s); Kuemmerle et al. 2009"
    )
    table = Table(title=title, caption=caption)
    table.add_column("error")
    table.add_column("mean", justify="right")
    table.add_column("std", justify="right")
    table.add_row("translational \\[m]", _num(result.trans_mean), _num(result.trans_std))
    table.add_row(
        "translational squared \\[m^2]", _num(result.trans_sq_mean), _num(result.trans_sq_std)
    )
    table.add_row("rotational \\[deg]", _num(result.rot_mean_deg, 3), _num(result.rot_std_deg, 3))
    table.add_row(
        "rotational squared \\[deg^2]", _num(result.rot_sq_mean, 3), _num(result.rot_sq_std, 3)
    )
    return table


def trajectory_table(stats: TrajectoryStats, title: str | None = None) -> Table:
    """evo's statistics (max, mean, median, min, rmse, sse, std) of translation and rotation."""
    if title is None:
        title = "Absolute trajectory error" if stats.metric == "ATE" else "Relative pose error"
        if stats.delta is not None:
            title += f" (delta {stats.delta} poses)"
    caption = f"{stats.n_matched} of {stats.n_estimate} estimated poses matched"
    if stats.metric == "RPE":
        caption = f"{stats.n_matched} pose pairs from {stats.n_estimate} estimated poses"
    if stats.alignment is not None:
        a = stats.alignment
        caption += f"; SE(2)-aligned by ({a.x:.3f} m, {a.y:.3f} m, {a.theta:.4f} rad)"
    table = Table(title=title, caption=caption)
    table.add_column("statistic")
    table.add_column("translation \\[m]", justify="right")
    table.add_column("rotation \\[deg]", justify="right")
    translation = stats.translation.as_dict()
    rotation = stats.rotation_deg.as_dict()
    for key in ("max", "mean", "median", "min", "rmse", "sse", "std"):
        table.add_row(key, _num(translation[key]), _num(rotation[key], 3))
    return table


def map_error_table(result: MapErrorResult, title: str = "Map error") -> Table:
    """Distance of mapped obstacles to the true walls (m) and the share of walls mapped."""
    table = Table(title=title, caption=f"{result.n_occupied} occupied cells in the estimated map")
    table.add_column("measure")
    table.add_column("value", justify="right")
    table.add_row("mean distance to true wall \\[m]", _num(result.mean))
    table.add_row("median \\[m]", _num(result.median))
    table.add_row("95th percentile \\[m]", _num(result.p95))
    table.add_row("max \\[m]", _num(result.max))
    table.add_row(
        f"true walls covered (within {result.coverage_tolerance:g} m)",
        "nan" if result.coverage != result.coverage else f"{100.0 * result.coverage:.1f} %",
    )
    return table
