"""Large messages (whole-hand frames, tactile images of hundreds of KB) without a page fault per frame.

glibc's allocator hands a buffer of more than 128 KB straight from the kernel and gives it back when it
is freed, or trims the heap's top once a few such buffers are free. The next 300 KB frame then
page-faults ~75 fresh pages, 1-2 us each: one ``bytes`` concatenation of 300 KB measured here took ~120
faults and 220 us, against 16 us with the buffers kept. Every large frame is such a buffer, on every
side: the encoder's, Zenoh's copy of a payload, the receiver's bytes. :func:`keep_large_buffers` raises
the two thresholds once per process, so these come from the heap and are reused. ``make bench`` measures
it side by side (docs/performance.md); ``network.keep_large_buffers: false`` turns it off.
"""

from __future__ import annotations

import ctypes
import os
import threading

#: glibc's mallopt parameters (malloc.h).
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
#: Buffers up to this size come from the heap, not straight from the kernel: a 1280 x 720 RGB image fits.
MMAP_THRESHOLD_BYTES = 4 << 20
#: Free memory the heap keeps at its top before giving it back: a few large frames in flight.
TRIM_THRESHOLD_BYTES = 16 << 20

_tune_lock = threading.Lock()
_kept: list[bool] = []  # the outcome of the one attempt of this process, once made


def large_buffers_kept() -> bool:
    """Whether this process keeps its large buffers (:func:`keep_large_buffers` applied)."""
    return bool(_kept) and _kept[0]


def keep_large_buffers() -> bool:
    """Keep freed buffers of up to 4 MB for reuse (glibc only; once per process); True if applied.

    A user's own ``MALLOC_MMAP_THRESHOLD_`` or ``MALLOC_TRIM_THRESHOLD_`` wins: nothing is changed then.
    """
    with _tune_lock:
        if not _kept:
            _kept.append(_apply())
        return _kept[0]


def _apply() -> bool:
    if os.environ.get("MALLOC_MMAP_THRESHOLD_") or os.environ.get("MALLOC_TRIM_THRESHOLD_"):
        return False
    try:
        libc = ctypes.CDLL(None)
        mallopt = libc.mallopt
        libc.gnu_get_libc_version  # noqa: B018 - only glibc has it, and only glibc's mallopt is meant
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    # Setting the mmap threshold by hand also stops glibc adjusting either threshold by itself.
    return bool(mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES)) and bool(
        mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)
    )
