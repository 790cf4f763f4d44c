"""Simulated world module: ``tmw run sim_world``."""

from modules.sim_world.module import SimWorld, SimWorldConfig

__all__ = ["SimWorld", "SimWorldConfig"]
