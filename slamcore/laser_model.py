"""What a laser scanner really reports, inferred from its readings.

Scanners code "no return" in their own way: SICK LMS 2xx logs carry 81.83 / 81.91 m, a
scanner set to 50 m may report 50.00, and some logs of convention centres report about
51.15 m. None of this is written in a CARMEN ``FLASER`` line. A reader that takes such a
value for a wall maps a ring of phantom walls around every pose. Three things are inferred
from a sample of scans:

- **the no-return value**: a spike at the top of the range histogram. Real returns spread
  over many centimetre bins. A no-return code piles thousands of readings into one or two
  bins, with next to nothing above it;
- **stuck beams**: a beam that reads the same value in almost every scan while its
  neighbours change. Examples are a padding beam or a blocked window. Its readings are
  dropped;
- **the beam layout** when a log does not give one, from the beam count (CARMEN's
  conventions for 180 / 181 / 360 / 361 beams and common scanners' fields of view).

:class:`LaserModelMonitor` keeps the same histogram over a live session's scans. It says
when a value that the declared laser does not explain starts to pile up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "BIN_M",
    "LaserModel",
    "LaserModelMonitor",
    "beam_layout",
    "infer_laser_model",
]

BIN_M = 0.01
"""Histogram bin width, m: the resolution of centimetre-coded scanners."""
HISTOGRAM_MAX_M = 120.0
"""Readings beyond this are lumped into the last bin (no indoor scanner reaches it)."""
MIN_NO_RETURN_M = 10.0
"""A spike below this is more likely a wall the robot faced for a while than a no-return code."""
SPIKE_MIN_COUNT = 50
"""A no-return spike has at least this many readings in the sample..."""
SPIKE_MIN_RATIO = 20.0
"""... and at least this many times the density of real returns around it."""
SPIKE_NEIGHBOURHOOD_M = 1.0
"""Half width of the window whose density is the background of a spike, m."""
SPIKE_CLUSTER_M = 0.5
"""Spikes this close below the highest one are the same code (for example 51.14 and 51.15)."""
ABOVE_SHARE = 0.02
"""At most this share of the spike's count may lie above it (the spike is at the top)."""
MIN_CODE_BEAMS = 10
"""A no-return code shows on at least this many beams (or a tenth of them)."""
STUCK_SHARE = 0.9
"""A beam is stuck when one value (to a centimetre) holds at least this share of its readings."""
STUCK_MIN_SCANS = 20
"""Stuck beams are only called with at least this many scans."""

# Fields of view of common scanners by beam count: (field of view rad, both ends included).
_LAYOUTS: dict[int, tuple[float, bool]] = {
    180: (math.pi, False),  # SICK LMS 2xx, 1 deg (CARMEN: -90 deg .. +89 deg)
    181: (math.pi, True),  # SICK LMS 2xx, 1 deg, both ends
    360: (math.pi, False),  # SICK LMS 2xx, 0.5 deg
    361: (math.pi, True),  # SICK LMS 2xx, 0.5 deg, both ends
    401: (math.pi, True),  # SICK LMS 2xx interlaced 0.45 deg
    541: (math.radians(270.0), True),  # SICK TiM 5xx / LMS 1xx, 0.5 deg
    683: (math.radians(240.0), False),  # Hokuyo URG-04LX (682 steps)
    721: (math.pi, True),  # SICK LMS 2xx, 0.25 deg
    811: (math.radians(270.0), True),  # SICK TiM 781, 0.33 deg
    1081: (math.radians(270.0), True),  # Hokuyo UTM-30LX, 0.25 deg
}


def beam_layout(n_beams: int) -> tuple[float, float, str]:
    """``(angle_min, angle_increment, source)`` of a scan with ``n_beams`` beams, rad.

    The field of view is centred on the laser's x axis. Known counts follow CARMEN and the
    common scanners; any other count is taken as 180 degrees with both ends included.
    ``source`` says which rule applied: ``"known"`` or ``"assumed"``.
    """
    if n_beams < 2:
        return 0.0, 0.0, "assumed"
    fov, inclusive = _LAYOUTS.get(n_beams, (math.pi, True))
    source = "known" if n_beams in _LAYOUTS else "assumed"
    increment = fov / (n_beams - 1 if inclusive else n_beams)
    return -fov / 2.0, increment, source


@dataclass(frozen=True)
class LaserModel:
    """What :func:`infer_laser_model` found in a sample of scans.

    Attributes
    ----------
    scans, beams : sample size; the beam count (the most common one).
    no_return_value : the spike's value, m (the most frequent bin of the code), or None.
    no_return_threshold : readings at or above this are "no return", m, or None.
    max_observed_range : the 99.9th percentile of the readings below the code, m.
    stuck_beams : indices of beams that read one value in almost every scan.
    stuck_values : the value each stuck beam reads, m.
    spikes : ``(value m, count)`` of every bin of the code.
    angle_min, angle_increment, layout_source : the beam layout (see :func:`beam_layout`).
    """

    scans: int
    beams: int
    no_return_value: float | None
    no_return_threshold: float | None
    max_observed_range: float
    stuck_beams: tuple[int, ...] = ()
    stuck_values: tuple[float, ...] = ()
    spikes: tuple[tuple[float, int], ...] = ()
    angle_min: float = 0.0
    angle_increment: float = 0.0
    layout_source: str = "assumed"
    notes: tuple[str, ...] = field(default_factory=tuple)

    def as_dict(self) -> dict:
        """JSON-ready summary (for status endpoints and ``slam info --json``)."""
        return {
            "scans": self.scans,
            "beams": self.beams,
            "no_return_value": self.no_return_value,
            "no_return_threshold": self.no_return_threshold,
            "max_observed_range": self.max_observed_range,
            "stuck_beams": list(self.stuck_beams),
            "stuck_values": list(self.stuck_values),
            "spikes": [[value, count] for value, count in self.spikes],
            "angle_min": self.angle_min,
            "angle_increment": self.angle_increment,
            "layout_source": self.layout_source,
            "notes": list(self.notes),
        }


def range_histogram(ranges: np.ndarray) -> np.ndarray:
    """Counts of finite positive readings per :data:`BIN_M` bin from 0 to :data:`HISTOGRAM_MAX_M`.

    ``ranges`` has any shape (metres). Bin ``k`` holds the readings that round to ``k`` cm.
    """
    values = np.asarray(ranges, dtype=np.float64).ravel()
    values = values[np.isfinite(values) & (values > 0.0)]
    n_bins = int(round(HISTOGRAM_MAX_M / BIN_M)) + 1
    bins = np.minimum(np.rint(values / BIN_M).astype(np.int64), n_bins - 1)
    return np.bincount(bins, minlength=n_bins)


def find_no_return(histogram: np.ndarray) -> tuple[float | None, tuple[tuple[float, int], ...]]:
    """The no-return threshold (m) of a range histogram, and the spike bins of the code.

    A bin is a spike when it holds :data:`SPIKE_MIN_COUNT` readings or more, and
    :data:`SPIKE_MIN_RATIO` times the median count of the bins within
    :data:`SPIKE_NEIGHBOURHOOD_M` around it. The code is the cluster of
    spikes within :data:`SPIKE_CLUSTER_M` below the highest spike from :data:`MIN_NO_RETURN_M`
    up, when at most :data:`ABOVE_SHARE` of its readings lie more than :data:`SPIKE_CLUSTER_M`
    above it. The threshold is
    the cluster's lowest bin: readings at or above it are "no return", as ``range_max``.
    """
    counts = np.asarray(histogram, dtype=np.float64)
    half = int(round(SPIKE_NEIGHBOURHOOD_M / BIN_M))
    index = np.arange(counts.size)
    # The background is the median density around each bin, so that one spike does not hide
    # another next to it (81.83 beside 81.91 in the SICK logs).
    candidates = (counts >= SPIKE_MIN_COUNT) & (index * BIN_M >= MIN_NO_RETURN_M)
    spikes = np.zeros(counts.size, dtype=bool)
    padded = np.pad(counts, half, mode="edge")
    for b in np.flatnonzero(candidates):  # a handful of bins, not one per reading
        background = float(np.median(padded[b : b + 2 * half + 1]))
        spikes[b] = counts[b] >= SPIKE_MIN_RATIO * max(background, 1.0)
    spike_bins = np.flatnonzero(spikes)
    if spike_bins.size == 0:
        return None, ()
    top = int(spike_bins[-1])
    cluster = spike_bins[spike_bins >= top - int(round(SPIKE_CLUSTER_M / BIN_M))]
    code_count = float(counts[cluster].sum())
    # Jitter of the code may lie a little above its main bin (51.10 beside 51.05).
    above = float(counts[top + int(round(SPIKE_CLUSTER_M / BIN_M)) + 1 :].sum())
    if above > ABOVE_SHARE * code_count:
        return None, ()
    threshold = round(float(cluster[0]) * BIN_M, 2)
    return threshold, tuple((round(float(b) * BIN_M, 2), int(counts[b])) for b in cluster)


def find_stuck_beams(ranges: np.ndarray) -> tuple[tuple[int, ...], tuple[float, ...]]:
    """Beams of ``ranges`` (n_scans, n_beams) whose readings are one value in almost every scan.

    A beam is stuck when the most frequent centimetre value of its finite readings holds at
    least :data:`STUCK_SHARE` of its scans while the scan as a whole changes (the robot moved:
    most other beams are not stuck). Needs :data:`STUCK_MIN_SCANS` scans.
    """
    ranges = np.asarray(ranges, dtype=np.float64)
    if ranges.ndim != 2 or ranges.shape[0] < STUCK_MIN_SCANS:
        return (), ()
    coded = np.where(np.isfinite(ranges), np.rint(ranges / BIN_M), -1.0)
    ordered = np.sort(coded, axis=0)
    # Longest run of one value per beam: compare each sorted value with the one STUCK_SHARE
    # of the scans further on.
    span = int(math.ceil(STUCK_SHARE * ranges.shape[0])) - 1
    same = ordered[span:] == ordered[: ordered.shape[0] - span]
    stuck = np.any(same & (ordered[: ordered.shape[0] - span] > 0), axis=0)
    if np.count_nonzero(stuck) > ranges.shape[1] // 4:
        return (), ()  # a robot standing still: the whole scan repeats, nothing is stuck
    beams = tuple(int(b) for b in np.flatnonzero(stuck))
    values = []
    for b in beams:
        column = coded[:, b]
        unique, counts = np.unique(column[column > 0], return_counts=True)
        values.append(round(float(unique[np.argmax(counts)]) * BIN_M, 2))
    return beams, tuple(values)


def _many_beams_reach(matrix: np.ndarray, threshold: float) -> bool:
    """A no-return code shows on many beams; a wall faced while standing still on a few."""
    with np.errstate(invalid="ignore"):
        beams = int(np.count_nonzero(np.any(matrix >= threshold, axis=0)))
    return beams >= min(MIN_CODE_BEAMS, max(matrix.shape[1] // 10, 1))


def infer_laser_model(ranges: np.ndarray | list[np.ndarray]) -> LaserModel:
    """Infer the no-return code, stuck beams and beam layout from a sample of scans.

    Parameters
    ----------
    ranges : (n_scans, n_beams) readings in metres, or a list of 1-D scans (scans whose beam
        count differs from the most common one are left out of the per-beam analysis).

    Returns
    -------
    LaserModel
    """
    scans = [np.asarray(r, dtype=np.float64).ravel() for r in ranges]
    scans = [s for s in scans if s.size > 0]
    if not scans:
        return LaserModel(0, 0, None, None, 0.0)
    counts = np.bincount([s.size for s in scans])
    beams = int(np.argmax(counts))
    matrix = np.array([s for s in scans if s.size == beams]).reshape(-1, beams)
    stuck, stuck_values = find_stuck_beams(matrix)
    keep = np.ones(beams, dtype=bool)
    keep[list(stuck)] = False
    sample = np.concatenate([matrix[:, keep].ravel()] + [s for s in scans if s.size != beams])
    threshold, spikes = find_no_return(range_histogram(sample))
    if threshold is not None and not _many_beams_reach(matrix[:, keep], threshold):
        threshold, spikes = None, ()
    finite = sample[np.isfinite(sample) & (sample > 0.0)]
    if threshold is not None:
        finite = finite[finite < threshold]
    max_observed = float(np.percentile(finite, 99.9)) if finite.size else 0.0
    angle_min, increment, source = beam_layout(beams)
    value = max(spikes, key=lambda item: item[1])[0] if spikes else None
    return LaserModel(
        scans=len(scans),
        beams=beams,
        no_return_value=value,
        no_return_threshold=threshold,
        max_observed_range=round(max_observed, 3),
        stuck_beams=stuck,
        stuck_values=stuck_values,
        spikes=spikes,
        angle_min=angle_min,
        angle_increment=increment,
        layout_source=source,
    )


class LaserModelMonitor:
    """Watches a live session's readings for a no-return code the declared laser misses.

    ``observe(ranges)`` adds one scan to the histogram. After ``min_scans`` scans,
    :meth:`warning` names a spike at the top of the histogram that lies below the declared
    ``range_max`` (so the engine takes those readings for walls): for example a scanner
    that reports "no return" as 51.15 m while the laser says 81.83 m.
    """

    def __init__(self, range_max: float, min_scans: int = 50) -> None:
        self.range_max = float(range_max)
        self.min_scans = int(min_scans)
        self.scans = 0
        self.histogram = np.zeros(int(round(HISTOGRAM_MAX_M / BIN_M)) + 1, dtype=np.int64)

    def observe(self, ranges: np.ndarray) -> None:
        self.scans += 1
        self.histogram += range_histogram(ranges)

    def model(self) -> tuple[float | None, tuple[tuple[float, int], ...]]:
        """The no-return threshold and spikes seen so far (see :func:`find_no_return`)."""
        return find_no_return(self.histogram)

    def warning(self) -> str | None:
        """A message when an undeclared no-return code shows, else None."""
        if self.scans < self.min_scans:
            return None
        threshold, spikes = self.model()
        if threshold is None or threshold >= self.range_max:
            return None
        value, count = max(spikes, key=lambda item: item[1])
        return (
            f"{count} readings of {value:.2f} m look like the scanner's no-return code, but the "
            f"laser declares range_max {self.range_max:.2f} m: they are mapped as walls; "
            f"set the laser's range_max (or laser.max_range) to {threshold:.2f}"
        )
