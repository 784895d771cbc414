"""``slam info LOG`` and ``slam perturb LOG --out LOG2 --seed S``."""

from __future__ import annotations

import math
from pathlib import Path

import typer
from rich.table import Table

from slamcore.cli.common import (
    DEFAULT_BASE,
    DEFAULT_IMU,
    DEFAULT_ODOM,
    DEFAULT_SCAN,
    BaseFrame,
    ImuTopic,
    OdomTopic,
    ScanTopic,
    console,
    fail,
    friendly_errors,
    progress_bar,
)
from slamcore.io.bags import BagTopics, is_bag
from slamcore.io.carmen import CarmenReader
from slamcore.io.perturb import OdometryDrift, perturb_log


def _join(values: set) -> str:
    return ", ".join(f"{v:g}" for v in sorted(values))


def info(
    log: Path = typer.Argument(
        ..., help="CARMEN log (.log, .clf, optionally .gz) or ROS bag (.bag, .db3, .mcap, folder)."
    ),
    lenient: bool = typer.Option(False, help="Skip malformed lines (counted) instead of failing."),
    scan_topic: ScanTopic = DEFAULT_SCAN,
    odom_topic: OdomTopic = DEFAULT_ODOM,
    imu_topic: ImuTopic = DEFAULT_IMU,
    base_frame: BaseFrame = DEFAULT_BASE,
) -> None:
    """Counts per message type, duration, beams, field of view and range of each laser."""
    if is_bag(log):
        _bag_info(log, BagTopics(scan_topic, odom_topic, imu_topic, base_frame))
        return
    reader = CarmenReader(log, lenient=lenient)
    lasers: dict[str, dict] = {}
    spans: dict[str, list[float]] = {}
    size = None if log.name.endswith(".gz") else log.stat().st_size
    with progress_bar(transient=True) as progress:
        task = progress.add_task(f"reading {log.name}", total=size, rate="")
        for record in reader:
            _summarise(record, spans, lasers)
            if record.line % 1000 == 0:
                progress.update(task, completed=reader.bytes_read)
    _print_info(log, reader, spans, lasers)


def _bag_info(log: Path, topics: BagTopics) -> None:
    """A bag's topics (type, count), its tf tree and the laser that replay would use."""
    from slamcore.io.rosbag import BagReader  # rosbags costs 8 MB of RSS: only for bags

    reader = BagReader(log, topics)
    table = Table(title=f"{log.name}")
    for column in ("topic", "type", "messages"):
        table.add_column(column, justify="right" if column == "messages" else "left")
    for topic, (kind, count) in reader.topics.items():
        table.add_row(topic, kind, str(count))
    console.print(table)
    frames = reader.frames()
    tree = ", ".join(f"{parent} -> {child}" for child, parent in sorted(frames.items()))
    console.print(f"tf: {tree or 'no tf or tf_static messages'}", highlight=False)
    spec = reader.laser_spec()
    mount = spec.mount
    console.print(
        f"laser: {spec.n_beams} beams from {math.degrees(spec.angle_min):.2f} deg, "
        f"{math.degrees(spec.angle_increment):.4f} deg apart, range {spec.range_min:g}.."
        f"{spec.range_max:g} m; mount in {topics.base_frame}: x {mount.x:.3f} m, "
        f"y {mount.y:.3f} m, yaw {math.degrees(mount.theta):.2f} deg",
        highlight=False,
    )


def _summarise(record, spans: dict[str, list[float]], lasers: dict[str, dict]) -> None:
    """Fold one record into the per-sensor time spans and laser summaries."""
    message = record.message
    # first record's stamp, latest stamp: GMapping logs hold ODOM lines stamped 0 out of order
    span = spans.setdefault(record.sensor, [message.timestamp, message.timestamp])
    span[1] = max(span[1], message.timestamp)
    if record.kind != "laser":
        return
    laser = lasers.setdefault(
        record.sensor,
        {
            "beams": set(),
            "fov": set(),
            "start": set(),
            "range_max": set(),
            "far": 0.0,
            "no_return": 0,
            "beams_total": 0,
        },
    )
    laser["beams"].add(message.n_beams)
    laser["fov"].add(round(math.degrees(message.angle_increment * (message.n_beams - 1)), 3))
    laser["start"].add(round(math.degrees(message.angle_min), 3))
    laser["range_max"].add(message.range_max)
    valid = message.ranges[message.valid_mask()]
    if valid.size:
        laser["far"] = max(laser["far"], float(valid.max()))
    laser["no_return"] += message.n_beams - int(valid.size)
    laser["beams_total"] += message.n_beams


def _print_info(log: Path, reader, spans: dict[str, list[float]], lasers: dict[str, dict]) -> None:
    messages = Table(title=f"{log.name}")
    messages.add_column("message")
    messages.add_column("count", justify="right")
    messages.add_column("first \\[s]", justify="right")
    messages.add_column("last \\[s]", justify="right")
    messages.add_column("rate \\[Hz]", justify="right")
    messages.add_column("out of order", justify="right")
    for sensor, count in sorted(reader.counts.items()):
        first, last = spans[sensor]
        rate = (count - 1) / (last - first) if count > 1 and last > first else float("nan")
        messages.add_row(
            sensor,
            str(count),
            f"{first:.3f}",
            f"{last:.3f}",
            f"{rate:.2f}",
            str(reader.out_of_order.get(sensor, 0)),
        )
    for name, count in sorted(reader.unknown.items()):
        messages.add_row(f"{name} (not read)", str(count), "", "", "", "")
    console.print(messages)

    if lasers:
        table = Table(title="Lasers")
        for column in (
            "sensor",
            "beams",
            "field of view \\[deg]",
            "first beam \\[deg]",
            "range max \\[m]",
            "farthest return \\[m]",
            "no return",
        ):
            table.add_column(column, justify="left" if column == "sensor" else "right")
        for sensor, laser in sorted(lasers.items()):
            share = 100.0 * laser["no_return"] / max(laser["beams_total"], 1)
            table.add_row(
                sensor,
                _join(laser["beams"]),
                _join(laser["fov"]),
                _join(laser["start"]),
                _join(laser["range_max"]),
                f"{laser['far']:.2f}",
                f"{laser['no_return']} ({share:.1f} %)",
            )
        console.print(table)

    model = reader.laser_model
    if model is not None:
        _print_laser_model(model)

    ordered = [span for span in spans.values() if span[1] >= span[0]]
    duration = max(s[1] for s in ordered) - min(s[0] for s in ordered) if ordered else 0.0
    console.print(
        f"duration {duration:.1f} s, {reader.lines_read} lines, "
        f"{reader.skipped} malformed lines skipped"
    )
    for warning in reader.warnings[:5]:
        console.print(f"[yellow]warning:[/] {warning}", highlight=False)


def _print_laser_model(model) -> None:
    """What the reader inferred about the scanner from its first scans."""
    table = Table(title=f"Inferred laser model (first {model.scans} scans)")
    table.add_column("item")
    table.add_column("value", justify="right")
    if model.no_return_threshold is None:
        code = "none found (readings spread to the top)"
    else:
        spikes = ", ".join(f"{value:.2f} m x {count}" for value, count in model.spikes)
        code = f"readings >= {model.no_return_threshold:.2f} m ({spikes})"
    table.add_row("no-return code", code)
    table.add_row("farthest real return (p99.9)", f"{model.max_observed_range:.2f} m")
    stuck = ", ".join(
        f"beam {beam} reads {value:.2f} m"
        for beam, value in zip(model.stuck_beams, model.stuck_values, strict=True)
    )
    table.add_row("stuck beams (dropped)", stuck or "none")
    layout = (
        f"{model.beams} beams from {math.degrees(model.angle_min):.2f} deg, "
        f"{math.degrees(model.angle_increment):.4f} deg apart ({model.layout_source})"
    )
    table.add_row("beam layout", layout)
    for note in model.notes:
        table.add_row("note", note)
    console.print(table)


def perturb(
    log: Path = typer.Argument(..., help="CARMEN log to read."),
    out: Path = typer.Option(..., "--out", help="Where to write the perturbed log."),
    seed: int = typer.Option(..., "--seed", help="Random seed (the same seed gives the same log)."),
    scale_error: float = typer.Option(0.02, help="Distance scale error (fraction)."),
    heading_bias: float = typer.Option(0.01, help="Heading drift [rad per metre], CCW positive."),
    trans_noise: float = typer.Option(0.02, help="Translation noise [m per sqrt(m)]."),
    rot_noise_per_m: float = typer.Option(0.005, help="Heading noise [rad per sqrt(m)]."),
    rot_noise_per_rad: float = typer.Option(0.02, help="Heading noise [rad per sqrt(rad)]."),
    lenient: bool = typer.Option(False, help="Drop malformed lines instead of failing."),
) -> None:
    """Add seeded odometry drift and noise to a log (ODOM lines and odom_* of scans)."""
    model = OdometryDrift(
        scale_error=scale_error,
        heading_bias=heading_bias,
        trans_noise=trans_noise,
        rot_noise_per_m=rot_noise_per_m,
        rot_noise_per_rad=rot_noise_per_rad,
    )
    if out.exists() and out.resolve() == log.resolve():
        fail(f"{out}: the output must not overwrite the input log")
    console.print(f"odometry model (seed {seed}):", highlight=False)
    for text in model.describe():
        console.print(f"  {text}", highlight=False)
    summary = perturb_log(log, out, model, seed, lenient=lenient)
    console.print(
        f"wrote {out}: {summary.n_odometry_poses} odometry poses perturbed, final drift "
        f"{summary.final_offset_m:.2f} m and {math.degrees(summary.final_heading_offset_rad):.1f}"
        f" deg; {summary.skipped_lines} malformed lines dropped",
        highlight=False,
    )


def register(app: typer.Typer) -> None:
    """Add ``info`` and ``perturb`` to ``app``."""
    app.command("info")(friendly_errors(info))
    app.command("perturb")(friendly_errors(perturb))
