"""Repositioning (thesis eqs. 3.11-3.13) and the circular angle error, as plain functions.

Passive perception never moves between taps; active perception moves the fingertip by
``x_target - x_l`` (eq. 3.12), where x_l is the position MAP (eq. 3.11) and x_target the fixation
position, the class at the fingertip's centre where passive perception is best (the thesis's 9 mm class).
Positions are millimetres of offset, positive toward the air.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from tactile_mw.errors import ConfigError

Mode = Literal["passive", "active"]
MODES: tuple[Mode, ...] = ("passive", "active")


def passive_move(map_position_mm: float, target_position_mm: float) -> float:
    """theta_repositioning = 0: stay where you are."""
    return 0.0


def active_move(map_position_mm: float, target_position_mm: float) -> float:
    """Eq. 3.12: pi(x_l) = x_target - x_l."""
    return float(target_position_mm - map_position_mm)


def reposition(mode: Mode, map_position_mm: float, target_position_mm: float) -> float:
    """The repositioning move of ``mode`` (eq. 3.13 adds it to the fingertip's position)."""
    if mode == "passive":
        return passive_move(map_position_mm, target_position_mm)
    if mode == "active":
        return active_move(map_position_mm, target_position_mm)
    raise ConfigError(f"mode: must be 'passive' or 'active', got {mode!r}")


def circular_error_deg(a_deg: float | np.ndarray, b_deg: float | np.ndarray) -> np.ndarray:
    """Absolute angle difference on the circle, in [0, 180] degrees: 355 vs 5 degrees is 10, not 350."""
    return np.asarray(np.abs((np.asarray(a_deg) - np.asarray(b_deg) + 180.0) % 360.0 - 180.0))
