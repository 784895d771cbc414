"""Checkpoints: an engine's ``state_dict()`` in one ``.npz`` file, no pickles.

:meth:`SlamEngine.state_dict` and :meth:`MonteCarloLocalizer.state_dict` give flat dictionaries
whose values are numpy arrays or JSON-ready values (numbers, strings, lists, dicts, None). The
arrays are stored under their keys, everything else as one JSON string ``meta``, with the
checkpoint ``format`` and the ``kind`` of engine. :mod:`slamcore.engine.build` rebuilds the
engine from the saved configuration and calls ``load_state_dict``; a resumed run continues
exactly as the uninterrupted one (``tests/test_checkpoint.py`` checks it bit for bit).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

__all__ = ["CHECKPOINT_FORMAT", "save_state", "load_state"]

CHECKPOINT_FORMAT = 2
"""2: ``kind`` in the metadata, front-ends saved through their ``state_dict`` (1 pickled some)."""


def save_state(
    path: str | Path, kind: str, state: dict[str, object], compressed: bool = False
) -> None:
    """Write ``state`` of an engine of ``kind`` to ``path`` (``.npz``, written atomically)."""
    arrays = {key: value for key, value in state.items() if isinstance(value, np.ndarray)}
    meta = {key: value for key, value in state.items() if not isinstance(value, np.ndarray)}
    if "meta" in arrays or {"format", "kind"} & meta.keys():
        raise ValueError("state keys 'meta', 'format' and 'kind' are reserved")
    meta |= {"format": CHECKPOINT_FORMAT, "kind": kind}
    arrays["meta"] = np.array(json.dumps(meta, default=_plain))
    path = Path(path)
    partial = path.with_name(path.name + ".partial")
    with open(partial, "wb") as handle:
        (np.savez_compressed if compressed else np.savez)(handle, **arrays)
    partial.replace(path)


def load_state(path: str | Path, kind: str) -> dict[str, object]:
    """The state saved by :func:`save_state`; ValueError unless it is a ``kind`` checkpoint."""
    with np.load(Path(path), allow_pickle=False) as data:
        state: dict[str, object] = {key: data[key] for key in data.files}
    if "meta" not in state:
        raise ValueError(f"{path}: not a checkpoint (no metadata)")
    meta = json.loads(str(state.pop("meta")))
    if meta.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: unknown checkpoint format {meta.get('format')!r}")
    if meta.get("kind") != kind:
        raise ValueError(f"{path}: not a {kind} checkpoint (holds {meta.get('kind')!r})")
    del meta["format"], meta["kind"]
    state.update(meta)
    return state


def _plain(value: object) -> object:
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON-ready: {type(value).__name__}")
