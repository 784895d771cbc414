"""Evaluation: ATE/RPE with evo's statistics, the Kuemmerle relations metric, and map error."""

from slamcore.eval.ate import ErrorStats, TrajectoryStats, align_se2, associate, ate, rpe
from slamcore.eval.map_error import MapErrorResult, map_error
from slamcore.eval.relations import RelationsResult, load_relations, score_relations

__all__ = [
    "ErrorStats",
    "MapErrorResult",
    "RelationsResult",
    "TrajectoryStats",
    "align_se2",
    "associate",
    "ate",
    "load_relations",
    "map_error",
    "rpe",
    "score_relations",
]
