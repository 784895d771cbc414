"""CARMEN log files: a streaming reader (the writer is :mod:`slamcore.io.carmen_writer`).

One message per line, whitespace-separated, ``#`` starts a comment line. The reader turns the
lines that carry sensor data into :mod:`slamcore.types` messages and skips everything else
(``PARAM``, ``SYNC``, ``TRUEPOS``, ``NEFF``, ... are counted in :attr:`CarmenReader.unknown`).

Formats (CARMEN ``logger/readlog.c``; ``host`` is the IPC host name)::

    ODOM x y theta tv rv accel ipc_timestamp host logger_timestamp
    FLASER n r_1..r_n x y theta odom_x odom_y odom_theta ipc_timestamp host logger_timestamp
    RLASER  (same as FLASER, rear laser)
    RAWLASER<k> laser_type start_angle fov angular_res max_range accuracy remission_mode
                n r_1..r_n m e_1..e_m ipc_timestamp host logger_timestamp       (new, k = 1..4)
    RAWLASER<k> n r_1..r_n ipc_timestamp host logger_timestamp                    (old)
    ROBOTLASER1 laser_type start_angle fov angular_res max_range accuracy remission_mode
                n r_1..r_n m e_1..e_m laser_x laser_y laser_theta robot_x robot_y robot_theta
                tv rv forward_safety_dist side_safety_dist turn_axis
                ipc_timestamp host logger_timestamp
    IMU ax ay az q0 q1 q2 q3 magx magy magz gx gy gz ipc_timestamp host logger_timestamp

Conventions chosen here
-----------------------
- The message timestamp is ``ipc_timestamp`` (the time the sensor data was published); the
  ``logger_timestamp`` is ignored. A trailing ``logger_timestamp`` may be missing.
- ``FLASER``/``RLASER``/old ``RAWLASER`` lines carry no geometry: as in CARMEN
  (``carmen_laser_guess_angle_increment``), beams start at -90 deg and are pi/180 apart for
  180 or 181 beams and pi/360 apart for 360 or 361 beams (so 180 and 360 beams end one step short
  of +90 deg; 181 and 361 include both ends); other counts spread over 180 deg with both ends.
- ``FLASER``/``RLASER`` carry no maximum range either. A reading at or above ``range_max`` means
  "no return" and is kept as it is (``LaserScan.valid_mask`` excludes it). ``range_max`` is,
  in order of precedence: the reader's ``range_max`` argument; the log's
  ``PARAM robot_front_laser_max`` (``robot_rear_laser_max`` for RLASER), unless the first scans
  contradict it with readings spread beyond it (edmonton declares 10 m and has returns out to
  43 m: such a value is a usage limit, and a note in the laser model says it was ignored); the
  no-return code
  inferred from the first 300 scans (:mod:`slamcore.laser_model`): a spike at the top of the
  range histogram below the SICK value (acapulco, edmonton and fhw report no return as about
  51.1 m), or a whole-metre value of 10 m or more that saturates the first scans (the ACES log
  reports no return as 50); else 81.83 m, because SICK LMS 2xx scanners in centimetre mode
  report errors and "no return" as codes 8183..8191 cm (81.83 appears in the Intel log, 81.91
  in FR079 and MIT CSAIL). :attr:`CarmenReader.laser_model` holds what was inferred.
- A beam that reads one value in almost every scan (acapulco's 181st beam always reads 50.00)
  is stuck: the reader turns its readings into NaN (no return).
- ``logged_pose`` of a FLASER line is its ``x y theta`` (the pose the logging program believed;
  in the shared corrected logs GMapping's corrected pose) and ``odom_pose`` its ``odom_*`` fields.
  For ROBOTLASER1, ``logged_pose`` is ``laser_pose`` and ``odom_pose`` is ``robot_pose``.
- IMU: CARMEN writes the orientation quaternion as ``q0 q1 q2 q3`` with ``q0`` the scalar (w)
  part, as the Xsens driver it comes from does. ``yaw`` is taken from the quaternion (None when
  it is all zeros), ``gyro_z`` from ``gz`` and the accelerations from ``ax``/``ay`` (NaN -> None).
- Timestamps that go backwards within one sensor are counted in :attr:`CarmenReader.out_of_order`
  and, by default, kept (GMapping's ``*.gfs.log`` files put an ODOM line stamped 0 after every
  scan; the ``out_of_order`` argument can drop them or make them an error).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterator
from contextlib import closing
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np

from slamcore.io.carmen_format import (
    LASER_SENSORS,
    OLD_STYLE_LASERS,
    RAW_LASERS,
    SICK_NO_RETURN_M,
    CarmenFormatError,
    LogLimits,
    LogTooLarge,
    flaser_geometry,
    log_text_lines,
)
from slamcore.io.carmen_writer import CarmenWriter
from slamcore.laser_model import LaserModel, infer_laser_model
from slamcore.types import ImuSample, LaserScan, Odometry, Pose2D, SensorDataError

__all__ = [
    "CarmenFormatError",
    "CarmenReader",
    "CarmenWriter",
    "LASER_SENSORS",
    "LogLimits",
    "LogRecord",
    "LogTooLarge",
    "SICK_NO_RETURN_M",
    "flaser_geometry",
    "log_trajectory",
    "read_log",
]

_RANGE_PARAMS = {"robot_front_laser_max": "FLASER", "robot_rear_laser_max": "RLASER"}
_PROBE_SCANS = 300  # scans read to infer the laser model
_SATURATION_SCANS = 100  # of which the whole-metre rule looks at the first
# A declared maximum range is a usage limit when more than this share of the probed readings,
# with at least _DECLARED_MAX_DISTINCT distinct centimetre values, lie beyond it (by the margin)
_DECLARED_MAX_BEYOND_SHARE = 0.01
_DECLARED_MAX_DISTINCT = 50
_DECLARED_MAX_MARGIN_M = 0.05
_MIN_SATURATION_M = 10.0  # shorter whole-metre maxima are more likely real walls than a limit
_MAX_STORED_WARNINGS = 1000

OutOfOrderPolicy = Literal["keep", "drop", "error"]


@dataclass(frozen=True, slots=True)
class LogRecord:
    """One sensor message read from a log.

    ``kind`` is ``"odom"``, ``"laser"`` or ``"imu"``; ``sensor`` the CARMEN message name;
    ``line`` the 1-based line number. ``logged_pose``/``odom_pose`` are set for laser records
    that carry them (see the module notes), else None.
    """

    kind: str
    sensor: str
    message: Odometry | LaserScan | ImuSample
    line: int
    logged_pose: Pose2D | None = None
    odom_pose: Pose2D | None = None


def _yaw_from_quaternion(w: float, x: float, y: float, z: float) -> float | None:
    if not all(math.isfinite(v) for v in (w, x, y, z)) or w == x == y == z == 0.0:
        return None
    return math.atan2(2.0 * (w * z + x * y), w * w + x * x - y * y - z * z)


class _LineError(Exception):
    """Internal: what is wrong with a line (the reader adds file and line number)."""


def _number(tokens: list[str], index: int, field: str) -> float:
    if index >= len(tokens):
        raise _LineError(f"missing field {field}")
    try:
        return float(tokens[index])
    except ValueError:
        raise _LineError(f"{field} is not a number: {tokens[index]!r}") from None


def _count(tokens: list[str], index: int, field: str) -> int:
    value = _number(tokens, index, field)
    if not value.is_integer() or value < 0:
        raise _LineError(f"{field} must be a non-negative integer, got {tokens[index]!r}")
    return int(value)


def _numbers(tokens: list[str], start: int, count: int, field: str) -> np.ndarray:
    chunk = tokens[start : start + count]
    if len(chunk) != count:
        raise _LineError(f"{field}: expected {count} values, line ends after {len(chunk)}")
    try:
        return np.array(chunk, dtype=np.float64)
    except ValueError:
        for offset, token in enumerate(chunk):
            try:
                float(token)
            except ValueError:
                raise _LineError(f"{field}[{offset}] is not a number: {token!r}") from None
        raise


def _check_tail(tokens: list[str], index: int, sensor: str) -> float:
    """Validate ``ipc_timestamp host [logger_timestamp]`` at ``index``; return the timestamp."""
    trailing = len(tokens) - index
    if trailing < 2:
        raise _LineError(
            f"{sensor}: expected ipc_timestamp and host after the data, found {max(trailing, 0)}"
            f" of {len(tokens)} fields"
        )
    if trailing > 3:
        raise _LineError(f"{sensor}: {trailing - 3} unexpected extra fields")
    timestamp = _number(tokens, index, "ipc_timestamp")
    if not math.isfinite(timestamp):
        raise _LineError(f"ipc_timestamp must be finite, got {tokens[index]!r}")
    return timestamp


def _pose(tokens: list[str], index: int, name: str) -> Pose2D:
    axes = ("x", "y", "theta")
    values = [_number(tokens, index + k, f"{name}_{axis}") for k, axis in enumerate(axes)]
    for value, axis in zip(values, axes, strict=True):
        if not math.isfinite(value):
            raise _LineError(f"{name} {axis} must be finite, got {value}")
    return Pose2D(values[0], values[1], values[2])


class CarmenReader:
    """Streaming reader of a CARMEN log (plain or gzip); iterate it for :class:`LogRecord`.

    Parameters
    ----------
    path
        Log file, plain text or gzip (detected from the content).
    lenient
        False: a malformed line raises :class:`CarmenFormatError`. True: it is skipped, counted
        in :attr:`skipped` and described in :attr:`warnings`.
    range_max
        Maximum range (m) of FLASER/RLASER lines; None chooses it as the module notes say.
    out_of_order
        What to do with a record whose timestamp is earlier than the previous record of the same
        sensor: ``"keep"`` it, ``"drop"`` it, or raise an ``"error"``. Always counted.
    limits
        Decompressed size and line length the reader takes (:class:`LogLimits`; lines are
        bounded by default). Passing them raises :class:`CarmenFormatError` naming the line
        (:class:`LogTooLarge` for the size), lenient or not: such a file is not a log.

    Each iteration opens the file anew and resets the counters. Attributes after iterating:
    ``skipped`` (malformed lines), ``skipped_lines``, ``warnings``, ``unknown`` (Counter of
    skipped message types), ``counts`` (Counter of records per sensor), ``out_of_order``
    (Counter per sensor), ``params`` (PARAM name -> value text), ``range_max`` (per sensor).
    """

    def __init__(
        self,
        path: str | Path,
        lenient: bool = False,
        range_max: float | None = None,
        out_of_order: OutOfOrderPolicy = "keep",
        limits: LogLimits = LogLimits(),
    ) -> None:
        self.path = Path(path)
        self.limits = limits
        if not self.path.is_file():
            raise FileNotFoundError(f"{self.path}: no such log file")
        if out_of_order not in ("keep", "drop", "error"):
            raise ValueError(f"out_of_order must be keep, drop or error, got {out_of_order!r}")
        if range_max is not None and not (math.isfinite(range_max) and range_max > 0):
            raise ValueError(f"range_max must be a positive number of metres, got {range_max}")
        self.lenient = lenient
        self.out_of_order_policy: OutOfOrderPolicy = out_of_order
        self._range_max_arg = range_max
        self._probed_range_max: float | None = None
        self._probed = False
        self._contradicted: set[str] = set()  # sensors whose declared range_max is set aside
        self.laser_model: LaserModel | None = None
        """What the first scans say about the scanner (no-return code, stuck beams)."""
        self._stuck_beams = np.zeros(0, dtype=np.int64)
        self._reset()

    def _reset(self) -> None:
        self.skipped = 0
        self.skipped_lines: list[int] = []
        self.warnings: list[str] = []
        self.unknown: Counter[str] = Counter()
        self.counts: Counter[str] = Counter()
        self.out_of_order: Counter[str] = Counter()
        self.params: dict[str, str] = {}
        self.range_max: dict[str, float] = {}
        self._param_range_max: dict[str, float] = {}
        self.lines_read = 0
        self.bytes_read = 0
        self._last_time: dict[str, float] = {}

    def __iter__(self) -> Iterator[LogRecord]:
        if self._range_max_arg is None and not self._probed:
            self._probe_laser()
            self._probed = True
        self._reset()
        with closing(log_text_lines(self.path, self.limits)) as lines:
            for number, text in enumerate(lines, start=1):
                self.lines_read = number
                self.bytes_read += len(text)
                record = self._read_line(text, number)
                if record is not None and self._accept_time(record):
                    self.counts[record.sensor] += 1
                    yield record

    def _read_line(self, text: str, number: int) -> LogRecord | None:
        tokens = text.split()
        if not tokens or tokens[0].startswith("#"):
            return None
        try:
            return self._parse(tokens, number)
        except (_LineError, SensorDataError) as exc:
            error = CarmenFormatError(self.path, number, str(exc))
            if not self.lenient:
                raise error from None
            self.skipped += 1
            self.skipped_lines.append(number)
            if len(self.warnings) < _MAX_STORED_WARNINGS:
                self.warnings.append(str(error))
            return None

    def _accept_time(self, record: LogRecord) -> bool:
        timestamp = record.message.timestamp
        last = self._last_time.get(record.sensor)
        if last is not None and timestamp < last:
            self.out_of_order[record.sensor] += 1
            if self.out_of_order_policy == "error":
                raise CarmenFormatError(
                    self.path,
                    record.line,
                    f"{record.sensor} ipc_timestamp goes backwards: {timestamp!r} after {last!r}",
                )
            return self.out_of_order_policy == "keep"
        self._last_time[record.sensor] = timestamp
        return True

    # -- parsing -------------------------------------------------------------------------------

    def _parse(self, tokens: list[str], number: int) -> LogRecord | None:
        name = tokens[0]
        if name == "ODOM":
            return self._parse_odom(tokens, number)
        if name in OLD_STYLE_LASERS:
            return self._parse_flaser(tokens, number)
        if name == "ROBOTLASER1":
            return self._parse_robotlaser(tokens, number)
        if name in RAW_LASERS:
            return self._parse_rawlaser(tokens, number)
        if name == "IMU":
            return self._parse_imu(tokens, number)
        if name == "PARAM" and len(tokens) >= 3:
            self._note_param(tokens[1], tokens[2])
        self.unknown[name] += 1
        return None

    def _note_param(self, key: str, value: str) -> None:
        self.params[key] = value
        sensor = _RANGE_PARAMS.get(key)
        if sensor is None:
            return
        try:
            metres = float(value)
        except ValueError:
            return
        if math.isfinite(metres) and metres > 0:
            self._param_range_max[sensor] = metres  # applies to the lines after it

    def _flaser_range_max(self, sensor: str) -> float:
        if self._range_max_arg is not None:
            value = self._range_max_arg
        else:
            declared = None if sensor in self._contradicted else self._param_range_max.get(sensor)
            value = declared or (self._probed_range_max or SICK_NO_RETURN_M)
        self.range_max[sensor] = value
        return value

    def _parse_odom(self, tokens: list[str], number: int) -> LogRecord:
        values = [_number(tokens, k, f) for k, f in enumerate(("x", "y", "theta", "tv", "rv"), 1)]
        _number(tokens, 6, "accel")
        timestamp = _check_tail(tokens, 7, "ODOM")
        odom = Odometry.create(timestamp, *values)
        return LogRecord("odom", "ODOM", odom, number)

    def _parse_flaser(self, tokens: list[str], number: int) -> LogRecord:
        sensor = tokens[0]
        n = _count(tokens, 1, "num_readings")
        if n == 0:
            raise _LineError(f"{sensor} has no readings")
        ranges = _numbers(tokens, 2, n, "ranges")
        if self._stuck_beams.size and n == self.laser_model.beams:
            ranges[self._stuck_beams] = np.nan  # a beam that reads one value whatever it faces
        logged = _pose(tokens, 2 + n, "pose")
        odom = _pose(tokens, 5 + n, "odom")
        timestamp = _check_tail(tokens, 8 + n, sensor)
        angle_min, increment = flaser_geometry(n)
        scan = LaserScan.create(
            timestamp, ranges, angle_min, increment, 0.0, self._flaser_range_max(sensor)
        )
        return LogRecord("laser", sensor, scan, number, logged, odom)

    def _parse_configured(
        self, tokens: list[str], sensor: str, extra_fields: int
    ) -> tuple[LaserScan, int]:
        """Parse a new-style RAWLASER/ROBOTLASER line up to the remissions.

        ``extra_fields`` counts the fields between the remissions and ``ipc_timestamp``.
        Returns the scan and the index of the first field after the remissions.
        """
        start_angle = _number(tokens, 2, "start_angle")
        _number(tokens, 3, "fov")
        resolution = _number(tokens, 4, "angular_res")
        max_range = _number(tokens, 5, "max_range")
        _number(tokens, 6, "accuracy")
        _number(tokens, 7, "remission_mode")
        n = _count(tokens, 8, "num_readings")
        if n == 0:
            raise _LineError(f"{sensor} has no readings")
        ranges = _numbers(tokens, 9, n, "ranges")
        m = _count(tokens, 9 + n, "num_remissions")
        remissions = _numbers(tokens, 10 + n, m, "remissions")
        intensities = remissions if m == n else None
        index = 10 + n + m
        timestamp = _check_tail(tokens, index + extra_fields, sensor)
        scan = LaserScan.create(
            timestamp, ranges, start_angle, resolution, 0.0, max_range, intensities
        )
        self.range_max[sensor] = max_range
        return scan, index

    def _parse_rawlaser(self, tokens: list[str], number: int) -> LogRecord:
        sensor = tokens[0]
        first = _count(tokens, 1, "num_readings or laser_type")
        if len(tokens) in (first + 4, first + 5):  # old: RAWLASERk n ranges ts host [logger_ts]
            return self._parse_old_rawlaser(tokens, number, first)
        scan, _ = self._parse_configured(tokens, sensor, 0)
        return LogRecord("laser", sensor, scan, number)

    def _parse_old_rawlaser(self, tokens: list[str], number: int, n: int) -> LogRecord:
        sensor = tokens[0]
        if n == 0:
            raise _LineError(f"{sensor} has no readings")
        ranges = _numbers(tokens, 2, n, "ranges")
        timestamp = _check_tail(tokens, 2 + n, sensor)
        angle_min, increment = flaser_geometry(n)
        scan = LaserScan.create(
            timestamp, ranges, angle_min, increment, 0.0, self._flaser_range_max(sensor)
        )
        return LogRecord("laser", sensor, scan, number)

    def _parse_robotlaser(self, tokens: list[str], number: int) -> LogRecord:
        scan, index = self._parse_configured(tokens, "ROBOTLASER1", 11)
        laser_pose = _pose(tokens, index, "laser_pose")
        robot_pose = _pose(tokens, index + 3, "robot_pose")
        fields = ("tv", "rv", "forward_safety_dist", "side_safety_dist", "turn_axis")
        for k, field in enumerate(fields):
            _number(tokens, index + 6 + k, field)
        return LogRecord("laser", "ROBOTLASER1", scan, number, laser_pose, robot_pose)

    def _parse_imu(self, tokens: list[str], number: int) -> LogRecord:
        fields = ("ax", "ay", "az", "q0", "q1", "q2", "q3", "magx", "magy", "magz")
        values = {f: _number(tokens, k + 1, f) for k, f in enumerate(fields)}
        _number(tokens, 11, "gx")
        _number(tokens, 12, "gy")
        gyro_z = _number(tokens, 13, "gz")
        timestamp = _check_tail(tokens, 14, "IMU")
        yaw = _yaw_from_quaternion(values["q0"], values["q1"], values["q2"], values["q3"])
        accel_x = values["ax"] if math.isfinite(values["ax"]) else None
        accel_y = values["ay"] if math.isfinite(values["ay"]) else None
        imu = ImuSample.create(timestamp, gyro_z, accel_x, accel_y, yaw)
        return LogRecord("imu", "IMU", imu, number)

    def _probe_laser(self) -> None:
        """Infer the no-return code and stuck beams from the first FLASER scans.

        Two rules find the no-return value: a whole-metre reading that saturates the first
        scans (a scanner configured for a shorter maximum reports it for every beam without a
        return; only values from 10 m up count, so that a robot standing 3.00 m from a wall is
        safe), and a spike at the top of the range histogram
        (:func:`slamcore.laser_model.infer_laser_model`), such as 51.15 m. A code at or above
        the SICK value is already covered by the default range_max. A declared
        ``robot_front_laser_max`` that the scans contradict is set aside
        (:func:`_declared_max_contradicted`).
        """
        scans: list[np.ndarray] = []
        declared: dict[str, float] = {}
        with closing(log_text_lines(self.path, self.limits)) as lines:
            for text in lines:
                if len(scans) >= _PROBE_SCANS:
                    break
                tokens = text.split()
                if len(tokens) >= 3 and tokens[0] == "PARAM" and tokens[1] in _RANGE_PARAMS:
                    declared[_RANGE_PARAMS[tokens[1]]] = _positive_or_nan(tokens[2])
                if not tokens or tokens[0] not in OLD_STYLE_LASERS:
                    continue
                try:
                    n = int(tokens[1])
                    scans.append(np.array(tokens[2 : 2 + n], dtype=np.float64))
                except (ValueError, IndexError):
                    continue
        if not scans:
            return
        model = infer_laser_model(scans)
        self._stuck_beams = np.asarray(model.stuck_beams, dtype=np.int64)
        code = model.no_return_threshold
        if code is None or model.no_return_value >= SICK_NO_RETURN_M:
            code = _whole_metre_saturation(scans[:_SATURATION_SCANS])
        self._probed_range_max = code
        notes = []
        for sensor, metres in declared.items():
            share = _declared_max_contradicted(scans, metres, code or SICK_NO_RETURN_M)
            if share is not None:
                self._contradicted.add(sensor)
                notes.append(
                    f"the log declares {sensor} range_max {metres:g} m, but {100 * share:.0f} % "
                    f"of the first scans' readings lie beyond it, spread up to "
                    f"{model.max_observed_range:.1f} m: taken as a usage limit, not as the "
                    "no-return code, and ignored"
                )
        self.laser_model = replace(model, notes=model.notes + tuple(notes))


def _positive_or_nan(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        return math.nan
    return value if math.isfinite(value) and value > 0 else math.nan


def _declared_max_contradicted(
    scans: list[np.ndarray], declared: float, code: float
) -> float | None:
    """The share of readings between ``declared`` and the no-return ``code``, when too many.

    A scanner's no-return code is one value (or a spike), so readings spread beyond a declared
    maximum are real returns: the declaration was a usage limit (edmonton's ``PARAM
    robot_front_laser_max 10`` over returns out to 43 m). At most
    :data:`_DECLARED_MAX_BEYOND_SHARE` of the readings there is taken as noise.
    """
    if not math.isfinite(declared) or declared >= code:
        return None
    readings = np.concatenate(scans)
    readings = readings[np.isfinite(readings) & (readings > 0.0)]
    if readings.size == 0:
        return None
    beyond = (readings > declared + _DECLARED_MAX_MARGIN_M) & (readings < code)
    if np.unique(np.rint(readings[beyond] / 0.01)).size < _DECLARED_MAX_DISTINCT:
        return None  # a few distinct values: codes, not returns
    share = float(np.count_nonzero(beyond)) / readings.size
    return share if share > _DECLARED_MAX_BEYOND_SHARE else None


def _whole_metre_saturation(scans: list[np.ndarray]) -> float | None:
    """A whole-metre maximum reading repeated over the first scans (10 m or more), or None."""
    best: float | None = None
    hits = 0
    scans_with_best = 0
    for ranges in scans:
        ranges = ranges[np.isfinite(ranges)]
        if ranges.size == 0:
            continue
        top = float(ranges.max())
        if best is None or top > best:
            best, hits, scans_with_best = top, 0, 0
        if top == best:
            hits += int(np.count_nonzero(ranges == best))
            scans_with_best += 1
    if best is None or not best.is_integer():
        return None
    if not _MIN_SATURATION_M <= best < SICK_NO_RETURN_M:
        return None
    if hits >= 3 and scans_with_best >= 2:
        return best
    return None


def read_log(
    path: str | Path,
    lenient: bool = False,
    range_max: float | None = None,
    out_of_order: OutOfOrderPolicy = "keep",
    limits: LogLimits = LogLimits(),
) -> CarmenReader:
    """Return a :class:`CarmenReader` over ``path`` (iterate it for :class:`LogRecord`)."""
    return CarmenReader(
        path, lenient=lenient, range_max=range_max, out_of_order=out_of_order, limits=limits
    )


def log_trajectory(
    path: str | Path, pose: Literal["logged", "odom"] = "logged", lenient: bool = False
) -> np.ndarray:
    """The laser-record poses of a log as float64 (n, 4) ``[t, x, y, theta]``, in file order.

    ``pose="logged"`` takes FLASER ``x y theta`` (ROBOTLASER1 ``laser_pose``), ``"odom"`` the
    ``odom_*`` fields (ROBOTLASER1 ``robot_pose``). Scans without poses (RAWLASER) are left out.
    """
    if pose not in ("logged", "odom"):
        raise ValueError(f"pose must be 'logged' or 'odom', got {pose!r}")
    rows = []
    for record in CarmenReader(path, lenient=lenient):
        chosen = record.logged_pose if pose == "logged" else record.odom_pose
        if record.kind == "laser" and chosen is not None:
            rows.append((record.message.timestamp, chosen.x, chosen.y, chosen.theta))
    return np.asarray(rows, dtype=np.float64).reshape(-1, 4)
