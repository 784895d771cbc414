"""Seeded odometry drift and noise, to test SLAM on logs whose odometry is too good.

The model works on odometry *increments*. Between two consecutive odometry poses the motion in
the frame of the first one is ``(dx, dy, dtheta)`` with length ``d = hypot(dx, dy)``. The
perturbed increment is

- translation: the same direction, length ``d (1 + scale_error) + N(0, trans_noise^2 d)``;
- rotation: ``dtheta + heading_bias d + N(0, rot_noise_per_m^2 d + rot_noise_per_rad^2 |dtheta|)``;

and the perturbed poses are these increments integrated from the first pose, which stays as it
is. ``scale_error`` is a wheel-radius error, ``heading_bias`` (rad per metre, CCW positive) a
track-width or wheel-radius mismatch that makes the robot believe it curves; the random terms
are random walks whose variance grows with distance travelled (m) and angle turned (rad), so the
noise does not depend on how often the log samples odometry.

:func:`perturb_log` applies it to every odometry pose of a CARMEN log in file order, so that
ODOM lines and the ``odom_*`` fields of laser lines stay consistent: ``ODOM x y theta``, FLASER /
RLASER ``odom_x odom_y odom_theta``, ROBOTLASER1 ``robot_pose`` (and ``laser_pose``, which is
odometry plus the laser offset). FLASER ``x y theta`` (the logged or corrected pose, never an
input to SLAM) and every other line are copied unchanged. The parameters are written into the
log's header comment.
"""

from __future__ import annotations

import gzip
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from slamcore.geometry import between, compose, wrap_angles
from slamcore.io.carmen import CarmenReader
from slamcore.io.carmen_format import open_log_text

__all__ = ["OdometryDrift", "PerturbSummary", "perturb_poses", "perturb_log"]


@dataclass(frozen=True)
class OdometryDrift:
    """Parameters of the odometry error model (see the module notes for the equations)."""

    scale_error: float = 0.02
    """Fractional error of travelled distance (0.02: odometry reports 2 % too far)."""
    heading_bias: float = 0.01
    """Systematic heading drift, rad per metre travelled (CCW positive); 0.01 = 0.57 deg/m."""
    trans_noise: float = 0.02
    """Random translation error, m per sqrt(m) travelled."""
    rot_noise_per_m: float = 0.005
    """Random heading error from driving, rad per sqrt(m) travelled."""
    rot_noise_per_rad: float = 0.02
    """Random heading error from turning, rad per sqrt(rad) turned."""

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not np.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value}")
        if self.scale_error <= -1.0:
            raise ValueError(f"scale_error must be above -1, got {self.scale_error}")
        for name in ("trans_noise", "rot_noise_per_m", "rot_noise_per_rad"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")

    def describe(self) -> list[str]:
        """One ``name = value unit`` text per parameter."""
        units = {
            "scale_error": "(fraction of distance)",
            "heading_bias": "rad/m",
            "trans_noise": "m/sqrt(m)",
            "rot_noise_per_m": "rad/sqrt(m)",
            "rot_noise_per_rad": "rad/sqrt(rad)",
        }
        return [f"{name} = {value:g} {units[name]}" for name, value in asdict(self).items()]


def perturb_poses(poses: np.ndarray, model: OdometryDrift, seed: int) -> np.ndarray:
    """Apply ``model`` to a chain of odometry poses (n, 3) ``[x, y, theta]``; returns (n, 3).

    Deterministic for a given ``seed``. The first pose is unchanged; zero increments stay zero.
    """
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] != 3:
        raise ValueError(f"poses must have shape (n, 3), got {poses.shape}")
    if poses.shape[0] < 2:
        return poses.copy()
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal((poses.shape[0] - 1, 2))
    step = between(poses[:-1], poses[1:])
    distance = np.hypot(step[:, 0], step[:, 1])
    turn = np.abs(step[:, 2])
    length = (
        distance * (1.0 + model.scale_error) + model.trans_noise * np.sqrt(distance) * noise[:, 0]
    )
    with np.errstate(invalid="ignore", divide="ignore"):
        gain = np.where(distance > 0.0, length / distance, 0.0)
    rot_sigma = np.sqrt(model.rot_noise_per_m**2 * distance + model.rot_noise_per_rad**2 * turn)
    dtheta = step[:, 2] + model.heading_bias * distance + rot_sigma * noise[:, 1]
    # Integrate the increments: heading first, then each translation rotated into the world.
    heading = poses[0, 2] + np.concatenate(([0.0], np.cumsum(dtheta)))
    c, s = np.cos(heading[:-1]), np.sin(heading[:-1])
    dx = gain * step[:, 0]
    dy = gain * step[:, 1]
    out = np.empty_like(poses)
    out[0] = poses[0]
    out[1:, 0] = poses[0, 0] + np.cumsum(c * dx - s * dy)
    out[1:, 1] = poses[0, 1] + np.cumsum(s * dx + c * dy)
    out[:, 2] = wrap_angles(heading)
    out[0, 2] = poses[0, 2]
    return out


@dataclass(frozen=True)
class PerturbSummary:
    """What :func:`perturb_log` did: poses changed, lines copied and the final drift (m, rad)."""

    n_odometry_poses: int
    n_lines: int
    final_offset_m: float
    final_heading_offset_rad: float
    skipped_lines: int


def _pose_slots(tokens: list[str]) -> list[int]:
    """Token indices of the odometry pose (and ROBOTLASER1 laser pose) of a line."""
    name = tokens[0]
    if name == "ODOM":
        return [1]
    if name in ("FLASER", "RLASER"):
        return [int(tokens[1]) + 5]
    if name == "ROBOTLASER1":
        n = int(tokens[8])
        m = int(tokens[9 + n])
        return [10 + n + m + 3, 10 + n + m]
    return []


def perturb_log(
    source: str | Path,
    destination: str | Path,
    model: OdometryDrift,
    seed: int,
    lenient: bool = False,
) -> PerturbSummary:
    """Write ``destination``: ``source`` with its odometry perturbed by ``model`` (seeded).

    Reads the log twice (streaming): once to collect the odometry chain in file order, once to
    rewrite the pose fields of the lines that carry odometry. Malformed lines raise
    :class:`~slamcore.io.carmen.CarmenFormatError`, or are dropped when ``lenient``.
    """
    source, destination = Path(source), Path(destination)
    if source.resolve() == destination.resolve():
        raise ValueError(f"{destination}: the output must not overwrite the input log")
    reader = CarmenReader(source, lenient=lenient)
    lines: list[int] = []
    chain: list[tuple[float, float, float]] = []
    for record in reader:
        if record.kind == "odom":
            chain.append((record.message.x, record.message.y, record.message.theta))
        elif record.odom_pose is not None:
            pose = record.odom_pose
            chain.append((pose.x, pose.y, pose.theta))
        else:
            continue
        lines.append(record.line)
    original = np.asarray(chain, dtype=np.float64).reshape(-1, 3)
    perturbed = perturb_poses(original, model, seed)
    by_line = dict(zip(lines, range(len(lines)), strict=True))
    skipped = set(reader.skipped_lines)

    header = [f"slam perturb: odometry drift and noise added with seed {seed}"]
    header += [f"slam perturb: {text}" for text in model.describe()]
    header.append(f"slam perturb: source {source.name}; FLASER x y theta left unchanged")
    n_lines = 0
    opener = gzip.open if destination.name.endswith(".gz") else open
    with open_log_text(source) as stream, opener(destination, "wt", encoding="utf-8") as out:
        for text in header:
            out.write(f"# {text}\n")
        for number, text in enumerate(stream, start=1):
            if number in skipped:
                continue
            index = by_line.get(number)
            if index is None:
                out.write(text if text.endswith("\n") else text + "\n")
            else:
                out.write(_rewrite(text.split(), original[index], perturbed[index]) + "\n")
            n_lines += 1
    if original.shape[0]:
        offset = float(np.hypot(*(perturbed[-1, :2] - original[-1, :2])))
        heading = float(wrap_angles(perturbed[-1, 2] - original[-1, 2]))
    else:
        offset = heading = 0.0
    return PerturbSummary(int(original.shape[0]), n_lines, offset, heading, len(skipped))


def _rewrite(tokens: list[str], old: np.ndarray, new: np.ndarray) -> str:
    slots = _pose_slots(tokens)
    for k, slot in enumerate(slots):
        if k == 0:
            pose = new
        else:  # ROBOTLASER1 laser pose = odometry (+) laser offset, offset kept
            laser = np.array([float(tokens[slot + i]) for i in range(3)])
            pose = compose(new, between(old, laser))
        tokens[slot : slot + 3] = [repr(float(v)) for v in pose]
    return " ".join(tokens)
