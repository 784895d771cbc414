"""Replay a shared log with drifted odometry, as the slow real-log tests do."""

from __future__ import annotations

from pathlib import Path

from slamcore.engine.build import build_engine
from slamcore.engine.config import EngineConfig
from slamcore.engine.replay import laser_spec_from_log, replay_log
from slamcore.eval.ate import ate
from slamcore.io.carmen import log_trajectory
from slamcore.io.perturb import OdometryDrift, perturb_log


def drifted_replay(datasets: Path, name: str, tmp_path: Path, drift_seed: int, particles: int):
    """The engine after replaying ``name`` with ``slam perturb``'s drift, and its ATE (m).

    ATE RMSE is SE(2)-aligned against the poses the log carries (GMapping's corrected ones).
    """
    log = tmp_path / f"{Path(name).name}-drifted.log"
    perturb_log(datasets / name, log, OdometryDrift(), seed=drift_seed)
    config = EngineConfig().with_overrides({"filter": {"particles": particles}})
    engine = build_engine(config, laser_spec_from_log(log), seed=0)
    replay_log(engine, log)
    result = ate(engine.trajectory(), log_trajectory(datasets / name), align=True, max_dt=0.05)
    return engine, result.translation.rmse
