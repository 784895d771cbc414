"""Map tiles for the live stream: which tiles changed between two snapshots, and their encoding.

Cells are ROS int8 (-1 unknown, 0..100), row 0 at the lowest y. A tile ``(tile_row, tile_col)``
covers rows ``tile_row*T .. +T`` and columns ``tile_col*T .. +T``, clipped at the map edge.
Payloads are zlib-compressed row-major bytes, then base64 (architecture.md, "Live stream schema").
"""

from __future__ import annotations

import base64
import zlib

import numpy as np

ZLIB_LEVEL = 6


def tile_shape(height: int, width: int, tile_size: int) -> tuple[int, int]:
    """Number of tile rows and columns covering an (height, width) map."""
    return -(-height // tile_size), -(-width // tile_size)


def changed_tiles(previous: np.ndarray, current: np.ndarray, tile_size: int) -> np.ndarray:
    """Boolean (tile_rows, tile_cols) mask of tiles where two same-shape int8 maps differ."""
    if previous.shape != current.shape:
        raise ValueError(f"shapes differ: {previous.shape} vs {current.shape}")
    height, width = current.shape
    rows, cols = tile_shape(height, width, tile_size)
    diff = np.zeros((rows * tile_size, cols * tile_size), dtype=bool)
    diff[:height, :width] = previous != current
    return diff.reshape(rows, tile_size, cols, tile_size).any(axis=(1, 3))


def encode_cells(cells: np.ndarray) -> str:
    """int8 array -> base64(zlib(row-major bytes))."""
    raw = np.ascontiguousarray(cells, dtype=np.int8).tobytes()
    return base64.b64encode(zlib.compress(raw, ZLIB_LEVEL)).decode("ascii")


def decode_cells(data: str, height: int, width: int) -> np.ndarray:
    """Inverse of :func:`encode_cells` (used by clients and tests)."""
    raw = zlib.decompress(base64.b64decode(data))
    return np.frombuffer(raw, dtype=np.int8).reshape(height, width)


def encode_tiles(cells: np.ndarray, mask: np.ndarray, tile_size: int) -> list[dict]:
    """Tile payloads for every True entry of ``mask``, in row-major tile order."""
    height, width = cells.shape
    tiles = []
    for tile_row, tile_col in np.argwhere(mask):
        row0, col0 = int(tile_row) * tile_size, int(tile_col) * tile_size
        block = cells[row0 : min(row0 + tile_size, height), col0 : min(col0 + tile_size, width)]
        tiles.append(
            {
                "col": col0,
                "row": row0,
                "width": int(block.shape[1]),
                "height": int(block.shape[0]),
                "data": encode_cells(block),
            }
        )
    return tiles
