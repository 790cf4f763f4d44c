"""Controller module: ``tmw run controller``."""

from modules.controller.module import Controller, ControllerConfig

__all__ = ["Controller", "ControllerConfig"]
