"""Loop-closure back end: a sparse SE(2) pose graph, submaps, branch-and-bound matching.

.. code-block:: python

    from slamcore.graph import LoopCloser, LoopClosureConfig
    closer = LoopCloser(LoopClosureConfig())
    node = closer.add_node(timestamp, pose, points_base_frame)   # after each filter update
    if closer.optimization_due:
        correction = closer.optimize()        # or optimize_snapshot(closer.snapshot()) in a thread
        closer.apply(correction)              # when the engine moves its particles by it

See ``docs/loop_closure.md`` for the design and the engine integration.
"""

from typing import TYPE_CHECKING

from slamcore._lazy import lazy_attributes
from slamcore.graph.config import LoopClosureConfig

if TYPE_CHECKING:
    from slamcore.graph.correction import Correction, GraphSnapshot, optimize_snapshot
    from slamcore.graph.correlative import CorrelativeMatcher, MatchResult
    from slamcore.graph.loop_closure import LoopCloser
    from slamcore.graph.pose_graph import OptimizationResult, PoseGraph
    from slamcore.graph.search import ClosureSearch, SearchReport
    from slamcore.graph.submap import Submap, SubmapBuilder
    from slamcore.graph.verification import Closure

#: Where each public name lives. They are imported on first use (PEP 562): the solver and the
#: matcher load scipy (about 25 MB of resident memory), which an engine whose loop closure is
#: off, and the config that only names this package's settings, never need.
_LAZY = {
    "Correction": "correction",
    "GraphSnapshot": "correction",
    "optimize_snapshot": "correction",
    "CorrelativeMatcher": "correlative",
    "MatchResult": "correlative",
    "LoopCloser": "loop_closure",
    "OptimizationResult": "pose_graph",
    "PoseGraph": "pose_graph",
    "ClosureSearch": "search",
    "SearchReport": "search",
    "Submap": "submap",
    "SubmapBuilder": "submap",
    "Closure": "verification",
}


__getattr__ = lazy_attributes(__name__, _LAZY)

__all__ = [
    "Closure",
    "ClosureSearch",
    "CorrelativeMatcher",
    "Correction",
    "GraphSnapshot",
    "LoopCloser",
    "LoopClosureConfig",
    "MatchResult",
    "OptimizationResult",
    "PoseGraph",
    "SearchReport",
    "Submap",
    "SubmapBuilder",
    "optimize_snapshot",
]
