"""The RBPF SLAM engine (GMapping class): ``SlamEngine`` and its ``EngineConfig``."""

from slamcore.engine.config import EngineConfig
from slamcore.engine.slam import SlamEngine

__all__ = ["EngineConfig", "SlamEngine"]
