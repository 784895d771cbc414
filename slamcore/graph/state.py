"""Plain-array (de)serialization of the loop closer's parts, for checkpoints.

Each function writes or reads the arrays of one part under a key prefix, so that the whole
state is one flat ``dict[str, np.ndarray]`` that ``np.savez`` stores as it is.
"""

from __future__ import annotations

import numpy as np

from slamcore.graph.submap import Submap, SubmapBuilder
from slamcore.graph.verification import Closure

__all__ = [
    "builder_from_state",
    "builder_state",
    "closures_from_state",
    "closures_state",
    "submap_from_state",
    "submap_state",
]


def closures_state(prefix: str, closures: list[Closure]) -> dict[str, np.ndarray]:
    return {
        f"{prefix}_ids": np.array(
            [(c.anchor, c.node, c.submap) for c in closures], dtype=np.int64
        ).reshape(-1, 3),
        f"{prefix}_measurements": np.array([c.measurement for c in closures]).reshape(-1, 3),
        f"{prefix}_information": np.array([c.information for c in closures]).reshape(-1, 3, 3),
        f"{prefix}_quality": np.array(
            [(c.score, c.ambiguity, c.mahalanobis2) for c in closures]
        ).reshape(-1, 3),
        f"{prefix}_weak_axes": np.array(
            [np.zeros(2) if c.weak_axis is None else c.weak_axis for c in closures]
        ).reshape(-1, 2),
    }


def closures_from_state(prefix: str, state: dict[str, np.ndarray]) -> list[Closure]:
    ids = state[f"{prefix}_ids"]
    weak = state.get(f"{prefix}_weak_axes", np.zeros((len(ids), 2)))  # absent before 2026-12-18
    rows = zip(
        ids,
        state[f"{prefix}_measurements"],
        state[f"{prefix}_information"],
        state[f"{prefix}_quality"],
        weak,
        strict=True,
    )
    return [
        Closure(
            int(a),
            int(j),
            int(s),
            z.copy(),
            info.copy(),
            float(q[0]),
            float(q[1]),
            float(q[2]),
            w.copy() if np.any(w) else None,
        )  # fmt: skip
        for (a, j, s), z, info, q, w in rows
    ]


def submap_state(prefix: str, submap: Submap) -> dict[str, np.ndarray]:
    return {
        f"{prefix}_meta": np.array(
            [submap.index, submap.anchor_node, submap.distance.shape[0], submap.distance.shape[1]],
            dtype=np.int64,
        ),
        f"{prefix}_geometry": np.array([submap.origin[0], submap.origin[1], submap.resolution]),
        f"{prefix}_node_ids": submap.node_ids,
        f"{prefix}_node_offsets": submap.node_offsets,
        f"{prefix}_distance": submap.distance,
        f"{prefix}_observed_bits": submap.observed_bits,
    }


def submap_from_state(prefix: str, state: dict[str, np.ndarray]) -> Submap:
    index, anchor, _, _ = (int(v) for v in state[f"{prefix}_meta"])
    origin_x, origin_y, resolution = state[f"{prefix}_geometry"]
    return Submap(
        index=index,
        anchor_node=anchor,
        node_ids=np.asarray(state[f"{prefix}_node_ids"], dtype=np.int64).copy(),
        node_offsets=np.asarray(state[f"{prefix}_node_offsets"], dtype=np.float64).copy(),
        origin=np.array([origin_x, origin_y]),
        resolution=float(resolution),
        distance=np.asarray(state[f"{prefix}_distance"], dtype=np.uint8).copy(),
        observed_bits=np.asarray(state[f"{prefix}_observed_bits"], dtype=np.uint8).copy(),
    )


def builder_state(prefix: str, builder: SubmapBuilder | None) -> dict[str, np.ndarray]:
    if builder is None:
        return {f"{prefix}_nodes": np.zeros(0, dtype=np.int64)}
    return {
        f"{prefix}_nodes": np.array(builder.node_ids, dtype=np.int64),
        f"{prefix}_index": np.array(builder.index),
        f"{prefix}_anchor_pose": builder.anchor_pose,
        f"{prefix}_offsets": np.array(builder.node_offsets).reshape(-1, 3),
        f"{prefix}_counts": np.array([p.shape[0] for p in builder.points], dtype=np.int64),
        f"{prefix}_points": np.concatenate(builder.points).reshape(-1, 2),
    }


def builder_from_state(
    prefix: str, state: dict[str, np.ndarray], resolution: float
) -> SubmapBuilder | None:
    nodes = state[f"{prefix}_nodes"]
    if nodes.size == 0:
        return None
    builder = SubmapBuilder(
        int(state[f"{prefix}_index"]), int(nodes[0]), state[f"{prefix}_anchor_pose"], resolution
    )
    counts = state[f"{prefix}_counts"]
    points = np.split(state[f"{prefix}_points"], np.cumsum(counts)[:-1])
    for node, offset, pts in zip(nodes, state[f"{prefix}_offsets"], points, strict=True):
        if builder.node_offsets:
            builder.travel_m += float(np.hypot(*(offset[:2] - builder.node_offsets[-1][:2])))
        builder.node_ids.append(int(node))
        builder.node_offsets.append(np.asarray(offset, dtype=np.float64).copy())
        builder.points.append(np.asarray(pts, dtype=np.float64).copy())
    return builder
