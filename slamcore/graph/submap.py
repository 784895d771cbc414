"""Local submaps: a window of consecutive scans fused into a small distance grid.

A submap lives in the frame of its *anchor* node (its first node), so that when the pose graph
moves the anchor, the submap moves rigidly with it (Hess et al. 2016, section IV: submaps are
built from a few consecutive scans and then only matched against, never changed).

While it grows (:class:`SubmapBuilder`) a submap keeps its scans' points in the anchor frame.
When finished it becomes a :class:`Submap`: hit cells at ``resolution``, their Euclidean
distance transform (``scipy.ndimage.distance_transform_edt``) stored as uint8 in steps of
``resolution / 8`` (clipped at 255 steps), nothing else. Matching derives from it

- the likelihood field ``exp(-d^2 / (2 sigma^2))`` (Thrun et al., Probabilistic Robotics, 6.4),
  quantized to uint8, and its max-precomputation stack for branch and bound
  (:meth:`Submap.precomputation_stack`, Hess et al. 2016, section V.C), on demand;
- the metric distance (m) for the Gauss-Newton refinement (:meth:`Submap.distance_field`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from slamcore.geometry import between, transform_points
from slamcore.graph._kernels import trace_rays

__all__ = ["Submap", "SubmapBuilder", "voxel_filter", "DISTANCE_STEPS_PER_CELL"]

DISTANCE_STEPS_PER_CELL = 8  # distance quantization: resolution / 8 per uint8 step
_MARGIN_CELLS = 4  # border around the points, so the likelihood falls off inside the grid
_WALL_GAP_M = 0.1  # consecutive returns closer than this (m) ...
_WALL_GAP_PER_RANGE = 0.08  # ... plus this much per metre of range lie on one surface
_OBSERVED_DILATION_CELLS = 2  # points a little behind a wall (range noise) still count


def voxel_filter(points: np.ndarray, voxel_size: float) -> np.ndarray:
    """Keep the first point of each ``voxel_size`` (m) square cell; (m, 2) -> (k, 2)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    points = points[np.all(np.isfinite(points), axis=1)]
    if points.shape[0] == 0 or voxel_size <= 0.0:
        return points
    keys = np.floor(points / voxel_size).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return points[np.sort(first)]


@dataclass(frozen=True, slots=True, eq=False)
class Submap:
    """A finished submap: a uint8 distance grid in its anchor node's frame.

    Attributes
    ----------
    index : the submap's number in its :class:`~slamcore.graph.loop_closure.LoopCloser`.
    anchor_node : graph node whose frame the grid is drawn in.
    node_ids : int64 (k,), the nodes whose scans built it.
    node_offsets : float64 (k, 3), each node's pose in the anchor frame at build time.
    origin : float64 (2,), anchor-frame position (m) of the lower-left corner of cell (0, 0).
    resolution : cell size (m).
    distance : uint8 (height, width), distance to the nearest hit in ``resolution / 8`` steps;
        row 0 is the lowest y.
    observed_bits : uint8, ``np.packbits`` of the (height, width) mask of observed cells (on a
        ray from a node to a hit, or within ``_OBSERVED_DILATION_CELLS`` of one).
    """

    index: int
    anchor_node: int
    node_ids: np.ndarray
    node_offsets: np.ndarray
    origin: np.ndarray
    resolution: float
    distance: np.ndarray
    observed_bits: np.ndarray
    centre: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "centre", self.node_offsets[:, :2].mean(axis=0))

    @property
    def shape(self) -> tuple[int, int]:
        return self.distance.shape

    def memory_bytes(self) -> int:
        """Bytes of the stored arrays (the grid dominates)."""
        arrays = (self.node_ids, self.node_offsets, self.origin, self.distance, self.observed_bits)
        return int(sum(a.nbytes for a in arrays))

    def observed(self) -> np.ndarray:
        """Bool (height, width): cells the submap's scans observed (free or hit)."""
        count = self.distance.size
        return np.unpackbits(self.observed_bits, count=count).reshape(self.distance.shape) > 0

    def distance_field(self) -> np.ndarray:
        """Distance (m) from each cell centre to the nearest hit, float32 (height, width)."""
        step = self.resolution / DISTANCE_STEPS_PER_CELL
        return self.distance.astype(np.float32) * np.float32(step)

    def likelihood(self, sigma: float) -> np.ndarray:
        """Likelihood field ``exp(-d^2 / (2 sigma^2))`` as uint8 (255 = 1), (height, width)."""
        d = self.distance_field()
        return np.round(255.0 * np.exp(-0.5 * (d / sigma) ** 2)).astype(np.uint8)

    def precomputation_stack(self, sigma: float, levels: int) -> tuple[np.ndarray, np.ndarray]:
        """Max-precomputation stack of the likelihood, and min-stack of the observed mask.

        Returns two uint8 arrays ``(levels, height + P, width + P)`` with ``P = 2^(levels - 1)``
        cells of padding (unobserved) on the low side of each axis: fine cell ``(row, col)`` is
        stack cell ``(row + P, col + P)``. ``likelihood[h, y, x]`` is the maximum of the
        likelihood (0 where unobserved) over ``[y, y + 2^h) x [x, x + 2^h)`` (Hess et al. 2016,
        eq. 14) and ``observed[h, y, x]`` the minimum of the observed mask over the same block;
        both are built by doubling the block size level by level.
        """
        pad = 1 << (levels - 1)
        height, width = self.distance.shape
        observed = self.observed()
        likelihood = np.zeros((levels, height + pad, width + pad), dtype=np.uint8)
        known = np.zeros((levels, height + pad, width + pad), dtype=np.uint8)
        likelihood[0, pad:, pad:] = np.where(observed, self.likelihood(sigma), 0)
        known[0, pad:, pad:] = observed
        for h in range(1, levels):
            s = 1 << (h - 1)
            likelihood[h] = _double_block(likelihood[h - 1], s, np.maximum)
            known[h] = _double_block(known[h - 1], s, np.minimum)
        return likelihood, known


def _wall_segments(scans: list[np.ndarray], origins: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Segments (k, 2) joining consecutive returns of each scan that lie on one surface.

    Two neighbouring beams' returns are joined when they are closer than ``_WALL_GAP_M`` plus
    ``_WALL_GAP_PER_RANGE`` times their range from the scan's origin (``origins`` (n, 2)): at
    long range and grazing incidence neighbouring returns of one wall lie far apart.
    """
    starts, ends = [], []
    for points, origin in zip(scans, origins, strict=True):
        if points.shape[0] < 2:
            continue
        gap = np.hypot(*(points[1:] - points[:-1]).T)
        reach = np.hypot(*(points[1:] - origin).T)
        near = gap < _WALL_GAP_M + _WALL_GAP_PER_RANGE * reach
        starts.append(points[:-1][near])
        ends.append(points[1:][near])
    if not starts:
        return np.zeros((0, 2)), np.zeros((0, 2))
    return np.concatenate(starts), np.concatenate(ends)


def _double_block(level: np.ndarray, shift: int, reduce) -> np.ndarray:
    """Blocks of twice the size: ``reduce`` of the four blocks ``shift`` cells apart.

    Cells beyond the high edge count as 0 (unobserved, zero likelihood).
    """
    out = level.copy()
    out[:, :-shift] = reduce(level[:, :-shift], level[:, shift:])
    out[:, -shift:] = reduce(level[:, -shift:], 0)
    rows = out.copy()
    out[:-shift, :] = reduce(rows[:-shift, :], rows[shift:, :])
    out[-shift:, :] = reduce(rows[-shift:, :], 0)
    return out


class SubmapBuilder:
    """A growing submap: collects scans in its anchor frame until :meth:`finish`.

    Parameters
    ----------
    index, anchor_node : the submap's number and the node whose frame it uses.
    anchor_pose : float64 (3,), the anchor node's pose (world frame) when the submap started.
    resolution : grid cell size (m).
    """

    def __init__(self, index: int, anchor_node: int, anchor_pose: np.ndarray, resolution: float):
        self.index = index
        self.anchor_node = anchor_node
        self.anchor_pose = np.asarray(anchor_pose, dtype=np.float64).copy()
        self.resolution = float(resolution)
        self.node_ids: list[int] = []
        self.node_offsets: list[np.ndarray] = []
        self.points: list[np.ndarray] = []
        self.travel_m = 0.0

    @property
    def n_nodes(self) -> int:
        return len(self.node_ids)

    def insert(self, node: int, pose: np.ndarray, points: np.ndarray) -> None:
        """Add node ``node`` at world ``pose`` (3,) with its scan ``points`` (m, 2), base frame."""
        offset = between(self.anchor_pose, pose)
        if self.node_offsets:
            self.travel_m += float(np.hypot(*(offset[:2] - self.node_offsets[-1][:2])))
        self.node_ids.append(int(node))
        self.node_offsets.append(offset)
        self.points.append(transform_points(offset, points))

    def memory_bytes(self) -> int:
        return int(sum(p.nbytes for p in self.points) + 24 * len(self.node_offsets))

    def finish(self) -> Submap:
        """Rasterize the collected points into a :class:`Submap` (the points are dropped)."""
        points = np.concatenate(self.points) if self.points else np.zeros((0, 2))
        offsets = np.array(self.node_offsets).reshape(-1, 3)
        if points.shape[0] == 0:
            points = offsets[:, :2] if offsets.shape[0] else np.zeros((1, 2))
            hits_ok = False
        else:
            hits_ok = True
        low = points.min(axis=0) - _MARGIN_CELLS * self.resolution
        high = points.max(axis=0) + _MARGIN_CELLS * self.resolution
        size = np.ceil((high - low) / self.resolution).astype(np.int64) + 1
        width, height = int(size[0]), int(size[1])
        cells = np.floor((points - low) / self.resolution).astype(np.int64)
        free = np.ones((height, width), dtype=bool)
        observed = np.zeros((height, width), dtype=np.uint8)
        if hits_ok:
            free[cells[:, 1], cells[:, 0]] = False
            # Join neighbouring returns of a scan so that walls are continuous lines: with
            # isolated hit cells the distance field ripples along a wall, and a corridor would
            # look constrained along its axis.
            segment_starts, segment_ends = _wall_segments(self.points, offsets[:, :2])
            walls = np.zeros((height, width), dtype=np.uint8)
            trace_rays(
                walls,
                (segment_starts - low) / self.resolution,
                (segment_ends - low) / self.resolution,
                2.0,
            )
            free &= walls == 0
            distance_m = ndimage.distance_transform_edt(free) * self.resolution
            counts = [p.shape[0] for p in self.points]
            starts = np.repeat(offsets[:, :2], counts, axis=0)
            trace_rays(
                observed, (starts - low) / self.resolution, (points - low) / self.resolution, 2.0
            )
            observed = ndimage.binary_dilation(
                observed > 0, iterations=_OBSERVED_DILATION_CELLS
            ).astype(np.uint8)
        else:
            distance_m = np.full((height, width), np.inf)
        steps = np.minimum(
            np.round(distance_m / (self.resolution / DISTANCE_STEPS_PER_CELL)), 255
        ).astype(np.uint8)
        return Submap(
            index=self.index,
            anchor_node=self.anchor_node,
            node_ids=np.array(self.node_ids, dtype=np.int64),
            node_offsets=offsets,
            origin=low,
            resolution=self.resolution,
            distance=steps,
            observed_bits=np.packbits(observed.ravel() > 0),
        )
