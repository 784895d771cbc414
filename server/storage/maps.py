"""Saved maps: ROS YAML + PGM, a PNG preview and ``meta.json`` per map folder, indexed in SQLite.

Layout: ``<data>/maps/<map_id>/{<name>.yaml, <name>.pgm, <name>.png, trajectory.tum, meta.json}``.
Each folder is built under a temporary name and renamed into place (:func:`atomic_directory`), so
an interrupted save leaves no half map; at startup, folders and index are reconciled. A name is
reserved for the whole save and the index row is inserted, never replaced, so of two saves under
one name exactly one succeeds and the other gets 409.
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import shutil
import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from PIL import Image

from server.errors import BadInput, Conflict, NotFound, TooLarge
from server.storage.files import atomic_directory, check_name, remove_temporaries
from server.storage.store import Store
from slamcore.grid import OccupancyGrid, load_ros_map, save_png, save_ros_map

log = logging.getLogger("slam.server")

MAP_FILES = ("yaml", "pgm", "png")
MEDIA_TYPES = {"yaml": "application/x-yaml", "pgm": "image/x-portable-graymap", "png": "image/png"}
DEFAULT_MAX_IMPORT_CELLS = 25_000_000
IMPORT_RESOLUTION_M = (0.001, 10.0)  # m per cell an imported map may have
IMPORT_ORIGIN_LIMIT_M = 100_000.0  # |origin x|, |origin y| of an imported map, m
SHARED_ORPHAN_AGE_S = 60.0
"""Seconds after which an unindexed map folder is no save in flight (a save renames its folder
into place and inserts its row within well under a second)."""


class MapStore:
    def __init__(
        self, root: Path, store: Store, max_import_cells: int = DEFAULT_MAX_IMPORT_CELLS
    ) -> None:
        self.root = Path(root)
        self.max_import_cells = max_import_cells
        self.root.mkdir(parents=True, exist_ok=True)
        self.store = store
        self._saving: set[str] = set()
        self._saving_lock = threading.RLock()

    def reconcile(self) -> None:
        """Drop half-written folders, index complete folders, forget rows without files.

        On a shared index (Postgres) other servers are saving meanwhile: a folder is indexed
        only once it is older than any save in flight (``SHARED_ORPHAN_AGE_S``), and a row
        without files is kept and reported, not forgotten (a server whose data folder is not
        the shared one must not empty the others' index).
        """
        in_flight_s = SHARED_ORPHAN_AGE_S if self.store.shared else 0.0
        removed = remove_temporaries(self.root, older_than_s=in_flight_s)
        if removed:
            log.info("removed %d unfinished map writes", removed)
        for folder in self.root.iterdir():
            meta_path = folder / "meta.json"
            if folder.is_dir() and meta_path.exists() and self.store.get_map(folder.name) is None:
                if in_flight_s and time.time() - folder.stat().st_mtime < in_flight_s:
                    continue  # maybe another server's save, between its rename and its insert
                meta = json.loads(meta_path.read_text())
                if not self.store.insert_map(meta["id"], meta["name"], meta):
                    name = meta["name"]
                    log.warning("map %s not indexed: its name %r is taken", folder.name, name)
        missing = [
            m for m in self.store.list_maps() if not (self.root / m["id"] / "meta.json").exists()
        ]
        for meta in missing:
            if self.store.shared:
                log.warning("map %s is in the shared index but not in %s", meta["id"], self.root)
            else:
                self.store.delete_map(meta["id"])

    def check_available(self, name: str) -> None:
        """Raise :class:`BadInput` for a bad name, :class:`Conflict` for one saved or in saving."""
        try:
            check_name(name)
        except ValueError as exc:
            raise BadInput(str(exc), "name") from None
        with self._saving_lock:
            if name in self._saving or self.store.map_name_taken(name):
                raise Conflict(f"a map named {name!r} exists", "name")

    @contextlib.contextmanager
    def _reserved(self, name: str) -> Iterator[None]:
        """Hold ``name`` for one save; a second save under it meanwhile gets :class:`Conflict`."""
        with self._saving_lock:
            self.check_available(name)
            self._saving.add(name)
        try:
            yield
        finally:
            with self._saving_lock:
                self._saving.discard(name)

    def save_grid(
        self,
        name: str,
        grid: OccupancyGrid,
        trajectory: np.ndarray | None,
        source: str,
        source_session: str | None = None,
        extra: dict[str, Any] | None = None,
    ) -> dict[str, Any]:
        """Write a grid (and trajectory (n, 4) t x y theta) as a new map; return its metadata.

        Raises :class:`Conflict` for a grid of no cells (a session before its first scan).
        """
        if grid.width * grid.height == 0:
            raise Conflict("the session has no map yet: send it scans first", "session_id")
        with self._reserved(name):
            return self._write(name, grid, trajectory, source, source_session, extra)

    def _write(
        self,
        name: str,
        grid: OccupancyGrid,
        trajectory: np.ndarray | None,
        source: str,
        source_session: str | None,
        extra: dict[str, Any] | None,
    ) -> dict[str, Any]:
        map_id = uuid.uuid4().hex[:12]
        trajectory = np.zeros((0, 4)) if trajectory is None else np.asarray(trajectory)
        meta = {
            "id": map_id,
            "name": name,
            "source": source,
            "source_session": source_session,
            "created_at": time.time(),
            "resolution": float(grid.resolution),
            "width": int(grid.width),
            "height": int(grid.height),
            "origin": [float(grid.origin[0]), float(grid.origin[1]), 0.0],
            "trajectory_points": int(trajectory.shape[0]),
            **(extra or {}),
        }
        with atomic_directory(self.root / map_id) as folder:
            save_ros_map(grid, folder / f"{name}.yaml")
            save_png(grid, folder / f"{name}.png")
            write_tum(folder / "trajectory.tum", trajectory)
            (folder / "meta.json").write_text(json.dumps(meta, indent=2))
        if not self.store.insert_map(map_id, name, meta):
            shutil.rmtree(self.root / map_id, ignore_errors=True)
            raise Conflict(f"a map named {name!r} exists", "name")
        return meta

    def import_ros(self, name: str, yaml_bytes: bytes, image_bytes: bytes, image_name: str):
        """Import a ROS map (YAML + PGM/PNG image); it is re-saved in the canonical format."""
        self.check_available(name)
        try:
            description = yaml.safe_load(yaml_bytes.decode("utf-8"))
        except (UnicodeDecodeError, yaml.YAMLError) as exc:
            raise BadInput(f"map YAML does not parse: {exc}", "yaml_file") from None
        if not isinstance(description, dict) or "resolution" not in description:
            raise BadInput("map YAML must be a mapping with image, resolution, origin", "yaml_file")
        check_import_bounds(description)
        suffix = Path(image_name or "map.pgm").suffix.lower()
        if suffix not in (".pgm", ".png"):
            raise BadInput("the image must be .pgm or .png", "image_file")
        self._check_image_size(image_bytes)
        scratch = self.root / f".tmp-import-{uuid.uuid4().hex}"
        scratch.mkdir()
        try:
            description["image"] = f"image{suffix}"
            (scratch / f"image{suffix}").write_bytes(image_bytes)
            (scratch / "map.yaml").write_text(yaml.safe_dump(description))
            try:
                grid = load_ros_map(scratch / "map.yaml")
            except Exception as exc:
                raise BadInput(f"cannot read the map: {exc}", "image_file") from None
        finally:
            shutil.rmtree(scratch, ignore_errors=True)
        return self.save_grid(name, grid, None, source="import")

    def _check_image_size(self, image_bytes: bytes) -> None:
        """Refuse an image of too many cells from its header, before decoding a pixel."""
        try:
            with Image.open(io.BytesIO(image_bytes)) as image:
                width, height = image.size
        except Image.DecompressionBombError:
            width = height = None
        except Exception as exc:  # Pillow raises many kinds for a broken header
            raise BadInput(f"cannot read the map image: {exc}", "image_file") from None
        if width is None or width * height > self.max_import_cells:
            size = "" if width is None else f" ({width} x {height})"
            raise TooLarge(
                f"image_file has too many cells{size}: at most {self.max_import_cells}",
                "image_file",
            )

    def get(self, map_id: str) -> dict[str, Any]:
        meta = self.store.get_map(map_id)
        if meta is None:
            raise NotFound(f"no map {map_id!r}", "map_id")
        return meta

    def list(self) -> list[dict[str, Any]]:
        return self.store.list_maps()

    def file(self, map_id: str, kind: str) -> Path:
        meta = self.get(map_id)
        if kind not in MAP_FILES:
            raise NotFound(f"no {kind} file", "kind")
        path = self.root / meta["id"] / f"{meta['name']}.{kind}"
        if not path.exists():
            raise NotFound(f"map {map_id} has no {kind} file", "kind")
        return path

    def load_grid(self, map_id: str) -> OccupancyGrid:
        return load_ros_map(self.file(map_id, "yaml"))

    def delete(self, map_id: str) -> None:
        self.get(map_id)
        self.store.delete_map(map_id)
        self.store.delete_map_features(map_id)
        shutil.rmtree(self.root / map_id, ignore_errors=True)


def check_import_bounds(description: dict[str, Any]) -> None:
    """Refuse a map YAML whose resolution or origin is out of range (:class:`BadInput`).

    Values of the wrong type are left to the map reader, which names them.
    """

    def number(value: Any) -> bool:
        return isinstance(value, int | float) and not isinstance(value, bool)

    resolution = description.get("resolution")
    low, high = IMPORT_RESOLUTION_M
    if number(resolution) and not low <= resolution <= high:
        raise BadInput(
            f"resolution must be {low} to {high} m per cell, got {resolution}",
            "yaml_file.resolution",
        )
    origin = description.get("origin")
    if isinstance(origin, list | tuple) and any(
        number(value) and not abs(value) <= IMPORT_ORIGIN_LIMIT_M for value in origin[:2]
    ):
        raise BadInput(
            f"origin x and y must be within {IMPORT_ORIGIN_LIMIT_M:g} m, got {origin}",
            "yaml_file.origin",
        )


def public_map(meta: dict[str, Any], prefix: str = "/api/v1/maps") -> dict[str, Any]:
    files = {kind: f"{prefix}/{meta['id']}.{kind}" for kind in MAP_FILES}
    return {
        key: meta.get(key)
        for key in (
            "id", "name", "source_session", "source", "created_at", "resolution",
            "width", "height", "origin", "trajectory_points",
        )
    } | {"files": files}  # fmt: skip


def write_tum(path: Path, trajectory: np.ndarray) -> None:
    """TUM lines ``t x y z qx qy qz qw`` for a planar trajectory (n, 4) t x y theta."""
    if trajectory.size == 0:
        path.write_text("")
        return
    t, x, y, theta = (trajectory[:, i] for i in range(4))
    zeros = np.zeros_like(t)
    table = np.column_stack((t, x, y, zeros, zeros, zeros, np.sin(theta / 2), np.cos(theta / 2)))
    np.savetxt(path, table, fmt="%.6f")
