"""The iCub hand's skin as one stream: 192 values per frame, in the order of ``/icub/skin/right_hand``.

Rows 0-59 are the five fingertips, 12 taxels each, in the order index, middle, ring, little, thumb; rows
60-95 are unused (zero); rows 96-143 are the palm's 48 taxels, of which 107, 119, 131 and 139 are thermal
pads (about 0); rows 144-191 are unused. (iCub skin documentation and the skinManager's hand port; 0-based.)

A hand tap is (192, samples). The simulated world writes the fingertips of its finger assembly into their
rows (the palm stays at 0: it does not touch the edge), the tactile sensor with the ``hand`` layout slices
the fingertips perception uses back out, stacked in order (:func:`stack_fingertips`), for the fused
perceiver (:class:`perception.fusion.FusedPerceiver`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from tactile_mw.errors import DataError

HAND_TAXELS = 192
FINGERTIP_TAXELS = 12
Finger = Literal["index", "middle", "ring", "little", "thumb"]
#: The first row of each fingertip in the hand stream.
FINGERTIP_FIRST_ROW: dict[str, int] = {"index": 0, "middle": 12, "ring": 24, "little": 36, "thumb": 48}
PALM_ROWS = range(96, 144)
PALM_THERMAL_PADS = (107, 119, 131, 139)


def fingertip_rows(finger: str) -> slice:
    """The rows of one fingertip in the hand stream."""
    if finger not in FINGERTIP_FIRST_ROW:
        raise DataError(f"finger: must be one of {', '.join(FINGERTIP_FIRST_ROW)}, got {finger!r}")
    first = FINGERTIP_FIRST_ROW[finger]
    return slice(first, first + FINGERTIP_TAXELS)


def assemble_hand(fingertips: Mapping[str, npt.NDArray[Any]], n_samples: int) -> npt.NDArray[np.uint8]:
    """A hand tap (192, samples) with the given fingertips' taps in their rows, every other row 0."""
    hand = np.zeros((HAND_TAXELS, n_samples), dtype=np.uint8)
    for finger, tap in fingertips.items():
        if tap.shape != (FINGERTIP_TAXELS, n_samples):
            raise DataError(
                f"{finger} fingertip: a tap must be ({FINGERTIP_TAXELS}, {n_samples}), got {tap.shape}"
            )
        hand[fingertip_rows(finger)] = tap
    return hand


def stack_fingertips(hand: npt.NDArray[Any], fingers: Sequence[str]) -> npt.NDArray[Any]:
    """The rows of ``fingers`` of a hand tap, stacked in that order: (len(fingers) x 12, samples)."""
    if hand.ndim != 2 or hand.shape[0] != HAND_TAXELS:
        raise DataError(f"hand tap: needs {HAND_TAXELS} rows (the iCub hand's skin), got shape {hand.shape}")
    return np.ascontiguousarray(np.vstack([hand[fingertip_rows(finger)] for finger in fingers]))
