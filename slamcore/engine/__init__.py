"""The RBPF SLAM engine (GMapping class): ``SlamEngine``, its ``EngineConfig`` and the one place
that builds engines from a configuration (:mod:`slamcore.engine.build`)."""

from slamcore.engine.build import build_engine, build_localizer, load_engine, load_localizer
from slamcore.engine.config import EngineConfig
from slamcore.engine.protocol import Engine, feed
from slamcore.engine.slam import SlamEngine

__all__ = [
    "Engine",
    "EngineConfig",
    "SlamEngine",
    "build_engine",
    "build_localizer",
    "feed",
    "load_engine",
    "load_localizer",
]
