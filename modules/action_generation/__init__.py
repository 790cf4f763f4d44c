"""Action generation module: ``tmw run action_generation``."""

from modules.action_generation.module import ActionGeneration, ActionGenerationConfig

__all__ = ["ActionGeneration", "ActionGenerationConfig"]
