"""Time alignment of asynchronous sensors and the time-sorted message buffer.

Every message is put on the common clock, ``t = t_sensor + clock_offset - transport_delay``,
checked against its stream (out of order within a window is accepted, older data is rejected and
counted with a reason), and stored in a time-sorted buffer that the fusion kernels replay.

Notes
-----
Multi-sensor fusion system paper (file 001), section 2.1: asynchronous reports are registered to
the fusion time before fusion.
"""

from __future__ import annotations

import bisect
from collections import Counter
from dataclasses import dataclass

import numpy as np

from slamcore.fusion.config import TimeAlignmentConfig

__all__ = [
    "SensorClock",
    "TimeAligner",
    "MessageBuffer",
    "RateHistory",
    "KIND_ODOM",
    "KIND_IMU",
    "N_VALUES",
]

KIND_ODOM = 0
KIND_IMU = 1
N_VALUES = 6
"""Columns of a buffered message: odometry ``x, y, theta, v, omega, weight``; IMU
``gyro_z, yaw, weight, gyro_z - bias, -, -`` (NaN marks a missing value)."""


@dataclass(frozen=True, slots=True)
class SensorClock:
    """Clock correction of one sensor: ``common = stamp + offset_s - delay_s`` (s)."""

    offset_s: float = 0.0
    delay_s: float = 0.0

    def to_common(self, stamp: float) -> float:
        return stamp + self.offset_s - self.delay_s


class TimeAligner:
    """Per-sensor clock correction and the out-of-order / stale gate.

    A message is accepted when its common time is no older than the newest accepted time of the
    same sensor minus ``window_s``. Rejections are counted per ``"sensor:reason"``.
    """

    def __init__(self, clocks: dict[str, SensorClock], window_s: float, max_gap_s: float) -> None:
        self.clocks = clocks
        self.window_s = window_s
        self.max_gap_s = max_gap_s
        self.newest: dict[str, float] = {}
        self.accepted: Counter[str] = Counter()
        self.out_of_order: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()
        self.dropouts: Counter[str] = Counter()

    @classmethod
    def from_config(cls, config: TimeAlignmentConfig) -> TimeAligner:
        clocks = {
            "odometry": SensorClock(config.odom_clock_offset_s, config.odom_delay_s),
            "imu": SensorClock(config.imu_clock_offset_s, config.imu_delay_s),
            "laser": SensorClock(config.laser_clock_offset_s, config.laser_delay_s),
        }
        return cls(clocks, config.out_of_order_window_s, config.max_gap_s)

    def to_common(self, sensor: str, stamp: float) -> float:
        clock = self.clocks.get(sensor)
        return stamp if clock is None else clock.to_common(stamp)

    def accept(self, sensor: str, stamp: float) -> float | None:
        """Common time of a message, or None (counted) when it is older than the window."""
        t = self.to_common(sensor, stamp)
        newest = self.newest.get(sensor)
        if newest is not None and t < newest:
            if t < newest - self.window_s:
                self.rejected[f"{sensor}:stale"] += 1
                return None
            self.out_of_order[sensor] += 1
        elif newest is not None and t - newest > self.max_gap_s:
            self.dropouts[sensor] += 1
        self.newest[sensor] = t if newest is None else max(newest, t)
        self.accepted[sensor] += 1
        return t

    def reject(self, sensor: str, reason: str) -> None:
        self.rejected[f"{sensor}:{reason}"] += 1

    def state_dict(self) -> dict[str, object]:
        """Newest time per sensor and the counters (the clocks come from the config)."""
        return {
            "newest": dict(self.newest),
            "accepted": dict(self.accepted),
            "out_of_order": dict(self.out_of_order),
            "rejected": dict(self.rejected),
            "dropouts": dict(self.dropouts),
        }

    def load_state_dict(self, state: dict[str, object]) -> None:
        self.newest = {str(k): float(v) for k, v in state["newest"].items()}
        for name in ("accepted", "out_of_order", "rejected", "dropouts"):
            setattr(self, name, Counter({str(k): int(v) for k, v in state[name].items()}))

    def is_live(self, sensor: str, t: float) -> bool:
        """Whether ``sensor`` has reported within ``max_gap_s`` before common time ``t``."""
        newest = self.newest.get(sensor)
        return newest is not None and t - newest <= self.max_gap_s

    def diagnostics(self) -> dict[str, object]:
        return {
            "accepted": dict(self.accepted),
            "out_of_order": dict(self.out_of_order),
            "rejected": dict(self.rejected),
            "rejected_total": int(sum(self.rejected.values())),
            "dropouts": dict(self.dropouts),
        }


class MessageBuffer:
    """Time-sorted odometry + IMU messages with one fused state row per message.

    ``valid_upto`` counts the leading messages whose output rows are up to date; inserting a
    message in the past lowers it, so the next query replays from there.
    """

    def __init__(
        self, state_size: int, cov_size: int = 1, capacity: int = 4096, keep_s: float = 30.0
    ) -> None:
        self.state_size = state_size
        self.keep_s = keep_s
        self.count = 0
        self.valid_upto = 0
        self.times = np.zeros(capacity)
        self.kinds = np.zeros(capacity, dtype=np.int64)
        self.values = np.zeros((capacity, N_VALUES))
        self.states = np.zeros((capacity, state_size))
        self.covariances = np.zeros((capacity, cov_size, cov_size))

    def insert(self, t: float, kind: int, values: tuple[float, ...]) -> bool:
        """Insert in time order; False (nothing stored) for an exact duplicate."""
        n = self.count
        index = int(np.searchsorted(self.times[:n], t, side="right"))
        if index > 0 and self.times[index - 1] == t and self.kinds[index - 1] == kind:
            return False
        if n == self.times.shape[0]:
            self._make_room(t)
            n = self.count
            index = int(np.searchsorted(self.times[:n], t, side="right"))
        if index < n:
            for array in (self.times, self.kinds, self.values, self.states, self.covariances):
                array[index + 1 : n + 1] = array[index:n].copy()
        self.times[index] = t
        self.kinds[index] = kind
        self.values[index, :] = np.nan
        self.values[index, : len(values)] = values
        self.count = n + 1
        self.valid_upto = min(self.valid_upto, index)
        return True

    def state_dict(self) -> dict[str, object]:
        """The whole buffer, spare capacity included (it decides when room is made)."""
        return {
            "count": self.count,
            "valid_upto": self.valid_upto,
            "times": self.times.copy(),
            "kinds": self.kinds.copy(),
            "values": self.values.copy(),
            "states": self.states.copy(),
            "covariances": self.covariances.copy(),
        }

    def load_state_dict(self, state: dict[str, object]) -> None:
        self.count = int(state["count"])
        self.valid_upto = int(state["valid_upto"])
        self.times = np.array(state["times"], dtype=np.float64)
        self.kinds = np.array(state["kinds"], dtype=np.int64)
        self.values = np.array(state["values"], dtype=np.float64)
        self.states = np.array(state["states"], dtype=np.float64)
        self.covariances = np.array(state["covariances"], dtype=np.float64)

    def _make_room(self, newest: float) -> None:
        n = self.count
        old = int(np.searchsorted(self.times[:n], max(newest, self.times[n - 1]) - self.keep_s))
        # Keep at least one processed row as the replay seed; grow when nothing is old enough.
        drop = min(old, max(self.valid_upto - 1, 0))
        if drop < n // 4:
            capacity = 2 * self.times.shape[0]
            for name in ("times", "kinds", "values", "states", "covariances"):
                array = getattr(self, name)
                grown = np.zeros((capacity, *array.shape[1:]), dtype=array.dtype)
                grown[:n] = array[:n]
                setattr(self, name, grown)
            return
        for array in (self.times, self.kinds, self.values, self.states, self.covariances):
            array[: n - drop] = array[drop:n].copy()
        self.count = n - drop
        self.valid_upto -= drop


class RateHistory:
    """Time-sorted yaw-rate samples (rad/s) and their integral over an interval (trapezoid)."""

    def __init__(self, keep_s: float = 30.0) -> None:
        self.keep_s = keep_s
        self.times: list[float] = []
        self.rates: list[float] = []

    def add(self, t: float, rate: float) -> None:
        index = bisect.bisect_right(self.times, t)
        self.times.insert(index, t)
        self.rates.insert(index, rate)
        if len(self.times) > 64 and self.times[0] < self.times[-1] - self.keep_s:
            cut = bisect.bisect_left(self.times, self.times[-1] - self.keep_s)
            del self.times[:cut]
            del self.rates[:cut]

    def newest(self) -> float | None:
        return self.times[-1] if self.times else None

    def state_dict(self) -> dict[str, object]:
        return {"times": list(self.times), "rates": list(self.rates)}

    def load_state_dict(self, state: dict[str, object]) -> None:
        self.times = [float(t) for t in state["times"]]
        self.rates = [float(r) for r in state["rates"]]

    def integrate(self, t0: float, t1: float, max_gap_s: float) -> float | None:
        """Integral of the rate over [t0, t1] (rad), or None when samples do not cover it."""
        times = self.times
        if len(times) < 2 or t1 <= t0:
            return 0.0 if t1 == t0 and times else None
        i0 = bisect.bisect_right(times, t0) - 1
        i1 = bisect.bisect_left(times, t1)
        if i0 < 0 or i1 >= len(times):
            # Allow a short hold of the last sample past the newest one.
            if i0 < 0 or t1 - times[-1] > max_gap_s:
                return None
            i1 = len(times) - 1
        t = np.array(times[i0 : i1 + 1])
        r = np.array(self.rates[i0 : i1 + 1])
        if t.size > 1 and np.max(np.diff(t)) > max_gap_s:
            return None
        grid = np.clip(t, t0, t1)
        values = np.interp(grid, t, r)
        total = float(np.sum(0.5 * (values[1:] + values[:-1]) * np.diff(grid)))
        if t1 > t[-1]:
            total += float(r[-1]) * (t1 - t[-1])
        return total
