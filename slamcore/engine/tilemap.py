"""Particle maps as copy-on-write tiles shared between particles.

Every particle of the RBPF owns an occupancy grid, but after resampling most of the children's
maps are identical to their parents'. GMapping shares unchanged map regions between particles
through reference-counted patches; this module does the same with fixed square tiles:

- a pool ``(capacity, T, T)`` float32 of log-odds tiles with a reference count per slot,
- per particle a tile table ``(N, nty, ntx)`` int32 of pool slots (-1 = tile never observed),
- resampling copies only the tables (``N x tiles`` integers) and recounts references,
- a write into a tile that another particle also references copies that tile first.

So the memory of N particles is one map plus the tiles where their maps really differ.
Cells are aligned to the world grid (cell ``floor(x / resolution)``), so growing the world only
enlarges the tables; the tile origin ``(otx, oty)`` says which world tile table entry (0, 0) is.

Change tracking: ``version`` increases with every insertion and resampling; each table entry
stamps the version at which it was last written, inherited through resampling, so
``changed_tiles`` can answer which tiles of a particle's map changed since a version.

Each slot also carries a max-pyramid of its positive log-odds (blocks of 2, 4, 8 cells), kept
exact on every write, so that the matcher reads coarse levels in one lookup.

API notes (additions to the contract of docs/architecture.md, "Engine internals"):
``insert_scans(..., usable_range=None)`` (GMapping's maxUrange), ``dense_log_odds``,
``tile_origin``/``origin``/``shape_tiles``, ``n_live_tiles``, ``tile_slots`` and
``kernel_view`` (for the matcher's kernels). The default ``tile_size`` is 32 (measured against
16 and 64 in docs/benchmarks.md).

Notes
-----
Grisetti, Stachniss, Burgard (2007), "Improved techniques for grid mapping with
Rao-Blackwellized particle filters", section V (the shared map representation of GMapping).
"""

from __future__ import annotations

import numpy as np

from slamcore._memory import gather_rows
from slamcore.engine import _map_kernels as kernels
from slamcore.grid.occupancy import L_FREE, L_MAX, L_MIN, L_OCC, OccupancyGrid

__all__ = ["TiledMapSet"]

# Defaults are the dense grid's (slamcore.grid.occupancy: hit 0.7, miss 0.4, clamps 0.12/0.97).
DEFAULT_L_OCC = L_OCC
DEFAULT_L_FREE = L_FREE
DEFAULT_L_MIN = L_MIN
DEFAULT_L_MAX = L_MAX
# Slots reserved up front: at least 256 + 48 per particle, and as many as fit in
# _RESERVED_BYTES of address space. np.empty memory is only resident once touched, and slots
# are handed out lowest first, so the reservation costs no RSS. It saves growing the pool,
# which copies it: the old and the new pool are both resident for a moment, so a growth would
# double the map's share of the peak RSS (acapulco: 160 MiB of tiles).
_RESERVED_SLOTS = 256
_RESERVED_SLOTS_PER_PARTICLE = 48
_RESERVED_BYTES = 512 << 20
_STATE_FORMAT = 1
_TABLE_ENTRY_BYTES = 12  # int32 slot + int64 stamp per particle and tile
MAX_TABLE_BYTES = 1 << 30
"""Largest tile tables growth may create (1 GiB; 30 particles at T = 32: 3.7 km x 3.7 km)."""


def _pyramid_size(tile_size: int) -> int:
    return sum((tile_size >> k) ** 2 for k in range(1, kernels.PYRAMID_LEVELS + 1))


class TiledMapSet:
    """The occupancy maps of ``n_particles`` particles, stored as shared copy-on-write tiles.

    Parameters
    ----------
    n_particles : number of particles (>= 1).
    resolution : cell size (m).
    tile_size : cells per tile side, a power of two >= 8 (lookups use shifts, and pyramid
        blocks of up to 8 cells never straddle two tiles).
    l_occ, l_free : log-odds added to a hit cell (> 0) and to a traversed cell (< 0).
    l_min, l_max : clamping bounds of a cell's log-odds.
    reserve_slots : pool slots to reserve up front (address space, resident once used);
        None = enough for a few minutes of mapping (``_RESERVED_BYTES``).
    """

    def __init__(
        self,
        n_particles: int,
        resolution: float = 0.05,
        tile_size: int = 32,
        l_occ: float = DEFAULT_L_OCC,
        l_free: float = DEFAULT_L_FREE,
        l_min: float = DEFAULT_L_MIN,
        l_max: float = DEFAULT_L_MAX,
        reserve_slots: int | None = None,
    ) -> None:
        if n_particles < 1:
            raise ValueError(f"n_particles must be >= 1, got {n_particles}")
        if not resolution > 0.0:
            raise ValueError(f"resolution must be > 0, got {resolution}")
        if tile_size < 8 or tile_size & (tile_size - 1):
            raise ValueError(f"tile_size must be a power of two >= 8, got {tile_size}")
        if not (l_occ > 0.0 > l_free and l_min < 0.0 < l_max):
            raise ValueError("need l_occ > 0 > l_free and l_min < 0 < l_max")
        self.resolution = float(resolution)
        self.tile_size = int(tile_size)
        self.l_occ, self.l_free = float(l_occ), float(l_free)
        self.l_min, self.l_max = float(l_min), float(l_max)
        self.version = 0
        self._pool = np.zeros((0, tile_size, tile_size), dtype=np.float32)
        self._pyramid = np.zeros((0, _pyramid_size(tile_size)), dtype=np.float32)
        self._refcount = np.zeros(0, dtype=np.int32)
        self._free_stack = np.zeros(0, dtype=np.int32)
        self._free_top = np.zeros(1, dtype=np.int64)
        self._tables = np.full((n_particles, 0, 0), -1, dtype=np.int32)
        self._stamps = np.zeros((n_particles, 0, 0), dtype=np.int64)
        self._rebased = np.zeros(n_particles, dtype=np.int64)
        self._tile_origin = np.zeros(2, dtype=np.int64)  # world tile (otx, oty) of entry (0, 0)
        self._high_water = 0  # slots below this have been used (are resident)
        slot_bytes = 4 * (tile_size * tile_size + _pyramid_size(tile_size))
        if reserve_slots is None:
            reserve_slots = max(
                _RESERVED_SLOTS + _RESERVED_SLOTS_PER_PARTICLE * n_particles,
                _RESERVED_BYTES // slot_bytes,
            )
        self._grow_pool(reserve_slots)

    def empty_like(self) -> TiledMapSet:
        """A new set of empty maps with the same particle count, resolution and log-odds."""
        return TiledMapSet(
            self.n_particles, self.resolution, self.tile_size,
            self.l_occ, self.l_free, self.l_min, self.l_max,
        )  # fmt: skip

    # ------------------------------------------------------------------ properties
    @property
    def n_particles(self) -> int:
        return int(self._tables.shape[0])

    @property
    def tile_origin(self) -> tuple[int, int]:
        """World tile index (tx, ty) of table entry (0, 0)."""
        return int(self._tile_origin[0]), int(self._tile_origin[1])

    @property
    def shape_tiles(self) -> tuple[int, int]:
        """Table size (ntx, nty) in tiles."""
        return int(self._tables.shape[2]), int(self._tables.shape[1])

    @property
    def origin(self) -> tuple[float, float]:
        """World (x, y) of the lower-left corner of the area the tables cover (m)."""
        size = self.tile_size * self.resolution
        return float(self._tile_origin[0] * size), float(self._tile_origin[1] * size)

    @property
    def n_live_tiles(self) -> int:
        """Pool slots in use (referenced by at least one particle)."""
        return int(self._pool.shape[0] - self._free_top[0])

    def memory_bytes(self) -> int:
        """Bytes held: the pool slots ever used (with their pyramids), the reference counts,
        the free-slot stack and the per-particle tables and stamps.

        Reserved but never used slots are left out: they are untouched ``np.empty`` pages,
        which the OS does not back with memory.
        """
        slot_bytes = (self._pool.nbytes + self._pyramid.nbytes) // max(self._pool.shape[0], 1)
        arrays = (self._refcount, self._free_stack, self._tables, self._stamps)
        return int(self._high_water * slot_bytes + sum(a.nbytes for a in arrays))

    def memory_breakdown(self) -> dict[str, int | float]:
        """Where the map memory goes: tiles shared by several particles and tiles of one.

        Returns ``shared_tiles`` (slots referenced by more than one particle),
        ``exclusive_tiles`` (slots of exactly one particle), ``tile_bytes`` (one slot with its
        pyramid), ``shared_bytes``, ``exclusive_bytes_per_particle`` (mean over particles),
        ``table_bytes`` (tile tables and stamps) and ``total_bytes`` (:meth:`memory_bytes`).
        """
        slot_bytes = (self._pool.nbytes + self._pyramid.nbytes) // max(self._pool.shape[0], 1)
        shared = int(np.count_nonzero(self._refcount > 1))
        exclusive = int(np.count_nonzero(self._refcount == 1))
        return {
            "shared_tiles": shared,
            "exclusive_tiles": exclusive,
            "tile_bytes": int(slot_bytes),
            "shared_bytes": shared * int(slot_bytes),
            "exclusive_bytes_per_particle": exclusive * slot_bytes / max(self.n_particles, 1),
            "table_bytes": int(self._tables.nbytes + self._stamps.nbytes),
            "total_bytes": self.memory_bytes(),
        }

    def kernel_view(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, int, int]:
        """``(pool, pyramid, tables, base_x, base_y, tile_shift)`` for read-only kernels.

        ``base_x``/``base_y`` are the world cell index of table cell (0, 0) and
        ``tile_size = 1 << tile_shift``; see :mod:`slamcore.engine._map_kernels` for the layout.
        """
        base = self._tile_origin * self.tile_size
        shift = self.tile_size.bit_length() - 1
        return self._pool, self._pyramid, self._tables, int(base[0]), int(base[1]), shift

    # ------------------------------------------------------------------ writing
    def insert_scans(
        self,
        sensor_poses: np.ndarray,
        ranges: np.ndarray,
        angles: np.ndarray,
        range_min: float,
        range_max: float,
        max_clear_range: float,
        particles: np.ndarray | None = None,
        usable_range: float | None = None,
        max_free_range: float | None = None,
    ) -> None:
        """Integrate one scan into the map of every particle (or of ``particles`` only).

        Parameters
        ----------
        sensor_poses : float64 (N, 3) world pose of the laser for each particle (m, rad);
            rows of particles not selected are ignored.
        ranges : float32 (n,) ranges (m). NaN, -inf and values below ``range_min`` carry no
            information and are skipped; +inf and values >= ``range_max`` mean "no return" and
            clear free space up to ``max_clear_range`` (0 disables clearing). Neither ever
            marks an obstacle.
        angles : float64 (n,) beam angles in the laser frame (rad).
        particles : int (P,) indices of the particles to update, default all.
        usable_range : real returns farther than this (m) mark no obstacle and only clear up
            to it (GMapping's ``maxUrange``); None = no limit.
        max_free_range : free space is cleared only this far from the sensor (m); a longer
            beam still marks its end point. None = the whole beam.
        """
        poses = np.ascontiguousarray(sensor_poses, dtype=np.float64)
        if poses.ndim != 2 or poses.shape != (self.n_particles, 3):
            raise ValueError(f"sensor_poses must be ({self.n_particles}, 3), got {poses.shape}")
        if not np.all(np.isfinite(poses)):
            raise ValueError("sensor_poses must be finite")
        ranges = np.ascontiguousarray(ranges, dtype=np.float32)
        angles = np.ascontiguousarray(angles, dtype=np.float64)
        if ranges.ndim != 1 or ranges.shape != angles.shape:
            raise ValueError(f"ranges {ranges.shape} and angles {angles.shape} must match (n,)")
        if particles is None:
            selected = np.arange(self.n_particles, dtype=np.int64)
        else:
            selected = np.ascontiguousarray(particles, dtype=np.int64).ravel()
            if selected.size and (selected.min() < 0 or selected.max() >= self.n_particles):
                raise ValueError("particle index out of range")
            if np.unique(selected).size != selected.size:
                raise ValueError("particles must not repeat")
        self.version += 1
        if selected.size == 0 or ranges.size == 0:
            return
        start, end, kind = kernels.beam_end_cells(
            poses, ranges, angles, float(range_min), float(range_max), float(max_clear_range),
            float(usable_range or 0.0), self.resolution, selected,
        )  # fmt: skip
        used = kind != kernels.BEAM_SKIP
        cells = np.concatenate((start, end[:, used, :].reshape(-1, 2)))
        self._ensure_cells(cells.min(axis=0), cells.max(axis=0))
        base = self._tile_origin * self.tile_size
        free_cells = 0 if not max_free_range else max(int(max_free_range / self.resolution), 1)
        position = 0
        while position < selected.size:
            position, need = kernels.insert_rays(
                self._pool, self._pyramid, self._refcount, self._free_stack, self._free_top,
                self._tables, self._stamps, self.version, int(base[0]), int(base[1]),
                self.tile_size, start, end, kind, selected, position,
                self.l_occ, self.l_free, self.l_min, self.l_max, free_cells,
            )  # fmt: skip
            if position < selected.size:
                capacity = self._pool.shape[0]
                self._grow_pool(max(2 * capacity, capacity + 2 * need))
        self._update_high_water()

    def resample(self, parents: np.ndarray) -> None:
        """Particle ``i`` of the new set takes the map of old particle ``parents[i]``.

        Only tables are copied; tiles are shared and reference-counted, and slots that no
        particle references any more return to the free list. ``len(parents)`` may differ from
        the old particle count.
        """
        parents = np.ascontiguousarray(parents, dtype=np.int64).ravel()
        if parents.size == 0:
            raise ValueError("resampling needs at least one parent")
        if parents.min() < 0 or parents.max() >= self.n_particles:
            raise ValueError("parent index out of range")
        self.version += 1
        old_n = self.n_particles
        self._tables = gather_rows(self._tables, parents)  # in place: no second table set
        self._stamps = gather_rows(self._stamps, parents)
        keeps_own_map = parents == np.arange(parents.size)
        if parents.size > old_n:
            keeps_own_map[old_n:] = False
        self._rebased = np.where(keeps_own_map, self._rebased[parents], self.version)
        self._recount()

    # ------------------------------------------------------------------ reading
    def dense_log_odds(self, particle: int) -> np.ndarray:
        """Float32 (H, W) log-odds of one particle's map over the table area, row 0 = lowest y."""
        self._check_particle(particle)
        return kernels.dense_log_odds(self._pool, self._tables[particle], self.tile_size)

    def to_grid(self, particle: int):
        """Dense :class:`slamcore.grid.OccupancyGrid` of one particle's map.

        Its origin is the lower-left corner of table tile (0, 0), so tile ``(tx, ty)`` (world
        tile index) starts at column ``(tx - otx) T`` and row ``(ty - oty) T``.
        """
        log_odds = self.dense_log_odds(particle)
        height, width = log_odds.shape
        grid = OccupancyGrid(
            resolution=self.resolution, width=width, height=height, origin=self.origin,
            l_occ=self.l_occ, l_free=self.l_free, l_min=self.l_min, l_max=self.l_max,
        )  # fmt: skip
        grid.log_odds = log_odds
        return grid

    def changed_tiles(self, particle: int, since_version: int) -> list[tuple[int, int]] | None:
        """World tile keys (tx, ty) of ``particle``'s map written after ``since_version``.

        ``None`` means "everything": the particle's map was replaced by another particle's at
        resampling (``parents[i] != i``) after ``since_version``.
        """
        self._check_particle(particle)
        if since_version < self._rebased[particle]:
            return None
        rows, cols = np.nonzero(self._stamps[particle] > since_version)
        otx, oty = self.tile_origin
        return [(int(c) + otx, int(r) + oty) for r, c in zip(rows, cols, strict=True)]

    def tile_slots(self, particle: int) -> np.ndarray:
        """Int32 (nty, ntx) pool slot of each table entry of ``particle`` (-1 unknown); a copy."""
        self._check_particle(particle)
        return self._tables[particle].copy()

    def snapshot(self, particle: int) -> TiledMapSet:
        """A one-particle copy of ``particle``'s map that later writes to this set never touch.

        Only that particle's tiles are copied (with their pyramids); the table keeps its
        extent and origin, so world cells index it as they index this set. What a pose tracker
        matches against while the filter update rewrites the maps in another thread.
        """
        self._check_particle(particle)
        table = self._tables[particle]
        used = table >= 0
        slots = table[used]
        out = TiledMapSet(
            1, self.resolution, self.tile_size, self.l_occ, self.l_free, self.l_min, self.l_max,
            reserve_slots=0,  # the copy is read only: no room to grow
        )  # fmt: skip
        out._pool = self._pool[slots]  # fancy indexing copies
        out._pyramid = self._pyramid[slots]
        remapped = np.full(table.shape, -1, dtype=np.int32)
        remapped[used] = np.arange(slots.size, dtype=np.int32)
        out._tables = remapped[None]
        out._stamps = self._stamps[particle : particle + 1].copy()
        out._rebased = self._rebased[particle : particle + 1].copy()
        out._tile_origin = self._tile_origin.copy()
        out._refcount = np.ones(slots.size, dtype=np.int32)
        out._free_stack = np.zeros(slots.size, dtype=np.int32)
        out._free_top = np.zeros(1, dtype=np.int64)
        out._high_water = int(slots.size)
        out.version = self.version
        return out

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict[str, np.ndarray]:
        """All state as numpy arrays (for ``np.savez``); only live tiles are stored."""
        live = np.flatnonzero(self._refcount > 0)
        remap = np.full(self._pool.shape[0] + 1, -1, dtype=np.int32)
        remap[live] = np.arange(live.size, dtype=np.int32)
        tables = remap[self._tables]  # -1 maps to remap[-1] = -1
        params = [self.resolution, self.tile_size, self.l_occ, self.l_free, self.l_min, self.l_max]
        return {
            "format": np.array(_STATE_FORMAT, dtype=np.int64),
            "params": np.array(params, dtype=np.float64),
            "version": np.array(self.version, dtype=np.int64),
            "tile_origin": self._tile_origin.copy(),
            "tiles": self._pool[live].copy(),
            "tables": tables,
            "stamps": self._stamps.copy(),
            "rebased": self._rebased.copy(),
        }

    @classmethod
    def from_state_dict(cls, state: dict[str, np.ndarray]) -> TiledMapSet:
        """Rebuild a map set saved by :meth:`state_dict`."""
        if int(state["format"]) != _STATE_FORMAT:
            raise ValueError(f"unknown tile map state format {int(state['format'])}")
        resolution, tile_size, l_occ, l_free, l_min, l_max = (float(v) for v in state["params"])
        tables = np.ascontiguousarray(state["tables"], dtype=np.int32)
        maps = cls(tables.shape[0], resolution, int(tile_size), l_occ, l_free, l_min, l_max)
        tiles = np.ascontiguousarray(state["tiles"], dtype=np.float32)
        if tiles.shape[0] > maps._pool.shape[0]:
            maps._grow_pool(tiles.shape[0] + _RESERVED_SLOTS)
        maps._pool[: tiles.shape[0]] = tiles
        maps._tables = tables.copy()
        maps._stamps = np.ascontiguousarray(state["stamps"], dtype=np.int64).copy()
        maps._rebased = np.ascontiguousarray(state["rebased"], dtype=np.int64).copy()
        maps._tile_origin = np.ascontiguousarray(state["tile_origin"], dtype=np.int64).copy()
        maps.version = int(state["version"])
        maps._recount()
        maps._update_high_water()
        kernels.rebuild_pyramids(maps._pool, maps._pyramid, maps._refcount)
        return maps

    # ------------------------------------------------------------------ internals
    def _check_particle(self, particle: int) -> None:
        if not 0 <= particle < self.n_particles:
            raise IndexError(f"particle {particle} out of range 0..{self.n_particles - 1}")

    def _recount(self) -> None:
        """Recompute reference counts from the tables and rebuild the free-slot stack."""
        slots = self._tables[self._tables >= 0]
        self._refcount = np.bincount(slots, minlength=self._pool.shape[0]).astype(np.int32)
        free = np.flatnonzero(self._refcount == 0)[::-1].astype(np.int32)
        self._free_stack = np.zeros(self._pool.shape[0], dtype=np.int32)
        self._free_stack[: free.size] = free
        self._free_top[0] = free.size

    def _update_high_water(self) -> None:
        used = np.flatnonzero(self._refcount)
        if used.size:
            self._high_water = max(self._high_water, int(used[-1]) + 1)

    def _grow_pool(self, capacity: int) -> None:
        old = self._pool.shape[0]
        if capacity <= old:
            return
        size = self.tile_size
        pool = np.empty((capacity, size, size), dtype=np.float32)  # new slots zeroed on use
        pool[:old] = self._pool
        self._pool = pool
        pyramid = np.empty((capacity, self._pyramid.shape[1]), dtype=np.float32)
        pyramid[:old] = self._pyramid
        self._pyramid = pyramid
        self._refcount = np.concatenate((self._refcount, np.zeros(capacity - old, np.int32)))
        free = self._free_stack[: self._free_top[0]]
        added = np.arange(capacity - 1, old - 1, -1, dtype=np.int32)
        stack = np.zeros(capacity, dtype=np.int32)
        stack[: added.size] = added
        stack[added.size : added.size + free.size] = free
        self._free_stack = stack
        self._free_top[0] = added.size + free.size

    def _ensure_cells(self, low: np.ndarray, high: np.ndarray) -> None:
        """Grow the tables so that world cells ``low..high`` (inclusive, (x, y)) are covered."""
        size = self.tile_size
        tile_low = np.floor_divide(low, size)
        tile_high = np.floor_divide(high, size)
        ntx, nty = self.shape_tiles
        if ntx == 0:
            self._tile_origin = tile_low.astype(np.int64)
            new_low, new_high = tile_low, tile_high
        else:
            new_low = np.minimum(tile_low, self._tile_origin)
            new_high = np.maximum(tile_high, self._tile_origin + np.array([ntx - 1, nty - 1]))
            if (
                np.array_equal(new_low, self._tile_origin)
                and new_high[0] < (self._tile_origin[0] + ntx)
                and new_high[1] < self._tile_origin[1] + nty
            ):
                return
            # Grow with margin so that a robot driving along an edge does not regrow each scan.
            margin = 2
            new_low = np.where(new_low < self._tile_origin, new_low - margin, new_low)
            old_high = self._tile_origin + np.array([ntx - 1, nty - 1])
            new_high = np.where(new_high > old_high, new_high + margin, new_high)
        shape_x, shape_y = (new_high - new_low + 1).astype(int)
        table_bytes = self.n_particles * int(shape_x) * int(shape_y) * _TABLE_ENTRY_BYTES
        if table_bytes > MAX_TABLE_BYTES:
            side = self.tile_size * self.resolution
            raise ValueError(
                f"map would span {shape_x * side:.0f} m x {shape_y * side:.0f} m "
                f"({table_bytes / 2**20:.0f} MiB of tile tables for {self.n_particles} "
                f"particles, limit {MAX_TABLE_BYTES / 2**20:.0f} MiB): a pose is almost "
                "surely wrong"
            )
        shift_x, shift_y = (self._tile_origin - new_low).astype(int) if ntx else (0, 0)
        n = self.n_particles
        tables = np.full((n, shape_y, shape_x), -1, dtype=np.int32)
        stamps = np.zeros((n, shape_y, shape_x), dtype=np.int64)
        if ntx:
            tables[:, shift_y : shift_y + nty, shift_x : shift_x + ntx] = self._tables
            stamps[:, shift_y : shift_y + nty, shift_x : shift_x + ntx] = self._stamps
        self._tables, self._stamps = tables, stamps
        self._tile_origin = new_low.astype(np.int64)
