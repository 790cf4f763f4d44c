"""Several fingertips' taps joined into one stacked tap: ``tmw run fingertip_taps``."""

from modules.fingertip_taps.module import FingertipTaps, FingertipTapsConfig

__all__ = ["FingertipTaps", "FingertipTapsConfig"]
