"""Tactile sensor module: ``tmw run tactile_sensor``."""

from modules.tactile_sensor.module import TactileSensor, TactileSensorConfig

__all__ = ["TactileSensor", "TactileSensorConfig"]
