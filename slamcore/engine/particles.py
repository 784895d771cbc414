"""Particles: poses, log-weights, and the trajectory tree that holds every particle's path.

Each filter update adds one tree node per particle (its new pose) whose parent is the node the
particle came from; resampling only copies node indices. The whole path of any particle is the
chain of parents from its node to the root, read out in one kernel call, so no particle ever
copies a trajectory. Nodes that no particle reaches any more are pruned now and then.
"""

from __future__ import annotations

import numpy as np

from slamcore.engine._tree_kernels import reachable_nodes, trace_path
from slamcore.engine.resampling import n_effective, normalize_log_weights

__all__ = ["TrajectoryTree", "ParticleSet"]


class TrajectoryTree:
    """Growable arrays of nodes: ``parent`` (-1 = root), ``pose`` (x, y, theta), ``step``.

    ``step`` is the index of the filter update that created the node (0 for the first scan).
    """

    def __init__(self, capacity: int = 1024) -> None:
        self.count = 0
        self.parent = np.full(capacity, -1, dtype=np.int64)
        self.pose = np.zeros((capacity, 3), dtype=np.float64)
        self.step = np.zeros(capacity, dtype=np.int64)

    def add(self, parents: np.ndarray, poses: np.ndarray, step: int) -> np.ndarray:
        """Append one node per row of ``poses`` (k, 3); return their indices (k,)."""
        k = poses.shape[0]
        self._reserve(self.count + k)
        index = np.arange(self.count, self.count + k, dtype=np.int64)
        self.parent[index] = parents
        self.pose[index] = poses
        self.step[index] = step
        self.count += k
        return index

    def path(self, node: int) -> np.ndarray:
        """Node indices from the root to ``node``, shape (length,)."""
        return trace_path(self.parent, int(node))

    def prune(self, leaves: np.ndarray) -> np.ndarray:
        """Drop nodes unreachable from ``leaves``; return the leaves' new indices."""
        keep = reachable_nodes(self.parent, self.count, np.ascontiguousarray(leaves, np.int64))
        remap = np.cumsum(keep) - 1
        old_parent = self.parent[: self.count][keep]
        new_parent = np.where(old_parent >= 0, remap[np.maximum(old_parent, 0)], -1)
        kept = int(keep.sum())
        self.pose[:kept] = self.pose[: self.count][keep]
        self.step[:kept] = self.step[: self.count][keep]
        self.parent[:kept] = new_parent
        self.parent[kept:] = -1
        self.count = kept
        return remap[leaves]

    def _reserve(self, needed: int) -> None:
        capacity = self.parent.shape[0]
        if needed <= capacity:
            return
        capacity = max(needed, 2 * capacity)
        self.parent = np.concatenate([self.parent, np.full(capacity - self.parent.size, -1)])
        self.pose = np.concatenate([self.pose, np.zeros((capacity - self.pose.shape[0], 3))])
        self.step = np.concatenate([self.step, np.zeros(capacity - self.step.size, np.int64)])

    @classmethod
    def chain(cls, poses: np.ndarray) -> TrajectoryTree:
        """One path: node ``k`` at ``poses[k]`` (steps 0..n-1), each the child of the last."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        n = poses.shape[0]
        tree = cls(capacity=max(1024, 2 * n))
        tree.parent[:n] = np.arange(-1, n - 1)
        tree.pose[:n] = poses
        tree.step[:n] = np.arange(n)
        tree.count = n
        return tree

    def state_dict(self) -> dict[str, np.ndarray]:
        n = self.count
        return {
            "parent": self.parent[:n].copy(),
            "pose": self.pose[:n].copy(),
            "step": self.step[:n].copy(),
        }

    @classmethod
    def from_state_dict(cls, state: dict[str, np.ndarray]) -> TrajectoryTree:
        tree = cls(capacity=max(1024, 2 * len(state["parent"])))
        n = len(state["parent"])
        tree.parent[:n] = state["parent"]
        tree.pose[:n] = state["pose"]
        tree.step[:n] = state["step"]
        tree.count = n
        return tree


class ParticleSet:
    """``N`` particles: ``poses`` (N, 3), ``log_weights`` (N,), ``nodes`` (N,) in ``tree``."""

    def __init__(self, count: int, initial_pose: np.ndarray | None = None) -> None:
        pose = np.zeros(3) if initial_pose is None else np.asarray(initial_pose, np.float64)
        self.poses = np.tile(pose, (count, 1))
        self.log_weights = np.zeros(count, dtype=np.float64)
        self.tree = TrajectoryTree()
        self.nodes = np.full(count, -1, dtype=np.int64)

    def __len__(self) -> int:
        return self.poses.shape[0]

    def weights(self) -> np.ndarray:
        """Normalized weights (N,)."""
        return normalize_log_weights(self.log_weights)

    def n_effective(self) -> float:
        """``1 / sum(w^2)`` of the normalized weights."""
        return n_effective(self.weights())

    def best(self) -> int:
        """Index of the heaviest particle (the lowest index on ties)."""
        return int(np.argmax(self.log_weights))

    def record(self, step: int, poses: np.ndarray | None = None) -> None:
        """Add a tree node per particle (child of its previous node) holding ``poses`` (N, 3).

        By default the nodes hold the particles' current poses; the engine stores the proposal
        means there, the best estimate of where each particle's path was.
        """
        poses = self.poses if poses is None else poses
        self.nodes = self.tree.add(self.nodes, poses, step)

    def resample(self, parents: np.ndarray) -> None:
        """Replace the set by copies of ``parents``; weights become uniform."""
        parents = np.asarray(parents, dtype=np.int64)
        self.poses = self.poses[parents].copy()
        self.nodes = self.nodes[parents].copy()
        self.log_weights = np.zeros(parents.size, dtype=np.float64)

    def path(self, particle: int) -> tuple[np.ndarray, np.ndarray]:
        """``(steps (L,), poses (L, 3))`` of one particle's trajectory, oldest first."""
        nodes = self.tree.path(int(self.nodes[particle]))
        return self.tree.step[nodes], self.tree.pose[nodes]

    def share_path(self, path: np.ndarray, poses: np.ndarray) -> None:
        """Every particle takes ``path`` (steps 0..n-1, (n, 3)) as its history, with its own
        current pose ``poses`` (N, 3); the weights become uniform (a loop-closure correction)."""
        self.tree = TrajectoryTree.chain(path)
        self.nodes = np.full(len(self), self.tree.count - 1, dtype=np.int64)
        self.poses = np.ascontiguousarray(poses, dtype=np.float64).copy()
        self.log_weights = np.zeros(len(self), dtype=np.float64)

    def prune_tree(self, slack: int = 4) -> None:
        """Compact the tree when it holds more than ``slack`` x the nodes a path needs."""
        if self.tree.count > slack * (self.tree.step[max(self.tree.count - 1, 0)] + 2) + 64:
            self.nodes = self.tree.prune(self.nodes)

    def state_dict(self) -> dict[str, np.ndarray]:
        state = {"poses": self.poses, "log_weights": self.log_weights, "nodes": self.nodes}
        state.update({f"tree_{k}": v for k, v in self.tree.state_dict().items()})
        return state

    @classmethod
    def from_state_dict(cls, state: dict[str, np.ndarray]) -> ParticleSet:
        particles = cls(len(state["poses"]))
        particles.poses = np.array(state["poses"], dtype=np.float64)
        particles.log_weights = np.array(state["log_weights"], dtype=np.float64)
        particles.nodes = np.array(state["nodes"], dtype=np.int64)
        particles.tree = TrajectoryTree.from_state_dict(
            {k: np.asarray(state[f"tree_{k}"]) for k in ("parent", "pose", "step")}
        )
        return particles
