"""Active perception module: ``tmw run active_perception``."""

from modules.active_perception.module import ActivePerception, ActivePerceptionConfig

__all__ = ["ActivePerception", "ActivePerceptionConfig"]
