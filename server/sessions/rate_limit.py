"""Per-session ingest rate limits: a token bucket per sensor, checked before any validation.

A robot's sensors have a plausible rate (2-D LiDARs scan at 5 to 50 Hz, wheel odometry and
IMUs report at up to a few hundred Hz). A session takes messages up to its limit, with bursts
of ``burst_s`` seconds' worth (a robot that reconnects sends what it buffered); beyond that they
are dropped and counted, before they cost any parsing into arrays, validation or engine time,
so one flooding robot cannot take the event loop and the cores from its neighbours.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from server.sessions.ingest_queue import IMU, ODOMETRY, SCAN


@dataclass(frozen=True, slots=True)
class RateLimits:
    """Messages per second (Hz) a live session takes, per sensor; None = no limit."""

    scan_hz: float | None
    odometry_hz: float | None
    imu_hz: float | None
    burst_s: float


class TokenBucket:
    """``rate_hz`` tokens a second, at most ``capacity`` saved up; one token per message.

    Not thread-safe by itself: the session calls it under its lock.
    """

    def __init__(self, rate_hz: float, capacity: float) -> None:
        self.rate_hz = rate_hz
        self.capacity = max(1.0, capacity)
        self._tokens = self.capacity
        self._updated = time.monotonic()

    def take(self, count: int = 1, now: float | None = None) -> int:
        """Take up to ``count`` tokens; return how many were taken (the messages admitted)."""
        now = time.monotonic() if now is None else now
        elapsed = max(0.0, now - self._updated)
        self._tokens = min(self.capacity, self._tokens + elapsed * self.rate_hz)
        self._updated = now
        taken = min(count, int(self._tokens))
        self._tokens -= taken
        return taken


def buckets_for(limits: RateLimits | None) -> dict[str, TokenBucket]:
    """One bucket per limited sensor kind (``scan``, ``odometry``, ``imu``)."""
    if limits is None:
        return {}
    rates = {SCAN: limits.scan_hz, ODOMETRY: limits.odometry_hz, IMU: limits.imu_hz}
    return {
        kind: TokenBucket(rate, rate * limits.burst_s)
        for kind, rate in rates.items()
        if rate is not None
    }
