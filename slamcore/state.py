"""Flat state dictionaries for checkpoints: one level of ``"part.key"`` names.

Every part of an engine that has state offers ``state_dict()`` (numpy arrays and JSON-ready
values) and ``load_state_dict(state)``; a whole engine's state nests its parts' under their
names with :func:`prefixed` and hands them back with :func:`section`.
"""

from __future__ import annotations

__all__ = ["prefixed", "section"]


def prefixed(prefix: str, state: dict[str, object]) -> dict[str, object]:
    """``state`` with every key put under ``prefix.``."""
    return {f"{prefix}.{key}": value for key, value in state.items()}


def section(state: dict[str, object], prefix: str) -> dict[str, object]:
    """The entries of ``state`` under ``prefix.``, with the prefix taken off."""
    start = prefix + "."
    return {key[len(start) :]: value for key, value in state.items() if key.startswith(start)}
