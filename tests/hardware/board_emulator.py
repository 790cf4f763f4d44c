"""A tactile board on a pseudo-terminal: frames of docs/hardware.md at 50 Hz, with injected faults.

The values of each frame come from a *source* (``frame(t_s) -> taxel values``): :class:`TapPlayer` plays
given taps for unit tests; the rig (``tests/hardware/rig.py``) presses the synthetic fingertip where the
GRBL emulator's z axis goes down. ``time_scale`` speeds the clock up, as in the GRBL emulator: at 10 the
board sends 500 frames a second, each still one 50 Hz sample.

Faults, each on the next frames sent: ``corrupt`` (a payload byte flipped: the CRC fails), ``truncate`` (the
frame is cut after its header, the next one follows at once), ``reorder`` (two frames swapped), ``drop``
(frames never sent: a gap in the sequence), ``bad_header`` (an unknown version), and ``noise`` bytes.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from modules.tactile_sensor.serial_board import encode_frame
from tests.hardware.pty_device import PtyDevice


class Source(Protocol):
    def frame(self, t_s: float) -> npt.NDArray[Any]: ...


class TapPlayer:
    """Zeros, except while playing a queued tap (taxels x samples) one column per frame."""

    def __init__(self, n_taxels: int = 12) -> None:
        self.n_taxels = n_taxels
        self._columns: deque[npt.NDArray[Any]] = deque()
        self._lock = threading.Lock()

    def play(self, tap: npt.NDArray[Any]) -> None:
        """Queue ``tap`` (taxels x samples, any integer range: the board's value type encodes it)."""
        with self._lock:
            self._columns.extend(np.asarray(tap).T)

    @property
    def playing(self) -> bool:
        with self._lock:
            return bool(self._columns)

    def frame(self, t_s: float) -> npt.NDArray[Any]:
        with self._lock:
            if self._columns:
                return self._columns.popleft()
        return np.zeros(self.n_taxels, dtype=np.uint8)


@dataclass
class BoardFaults:
    corrupt: int = 0
    truncate: int = 0
    reorder: int = 0
    drop: int = 0
    bad_header: int = 0
    noise: bytes = b""


class BoardEmulator(PtyDevice):
    def __init__(
        self,
        source: Source,
        *,
        rate_hz: float = 50.0,
        time_scale: float = 1.0,
        baud: int = 115200,
        value_type: int = 0,
        link: Path | None = None,
    ) -> None:
        super().__init__(baud, link, "board-emulator")
        self.source = source
        self.rate_hz = rate_hz
        self.time_scale = time_scale
        self.value_type = value_type
        self.faults = BoardFaults()
        self.sequence = 0
        self.sent = 0  # frames written, good or not
        self._held: bytes | None = None

    def _run(self) -> None:
        period = 1.0 / (self.rate_hz * self.time_scale)
        began = time.monotonic()
        next_at = began
        while not self._stop.is_set():
            now = time.monotonic()
            if now < next_at:
                self._stop.wait(next_at - now)
                continue
            next_at += period
            if next_at < now - 10 * period:
                next_at = now  # fell far behind (a loaded machine): do not burst to catch up
            with self.lock:
                if not self._plugged(now):
                    continue
                self._poll()  # the board ignores what the host sends; this notes whether it listens
                values = self.source.frame((now - began) * self.time_scale)
                self._emit(encode_frame(self.sequence, values, self.value_type))
                self.sequence = (self.sequence + 1) & 0xFFFF

    def _emit(self, frame: bytes) -> None:
        f = self.faults
        if f.drop:
            f.drop -= 1
            return
        if f.bad_header:
            f.bad_header -= 1
            frame = frame[:2] + bytes([frame[2] + 1]) + frame[3:]
        elif f.corrupt:
            f.corrupt -= 1
            middle = 7 + (len(frame) - 9) // 2
            frame = frame[:middle] + bytes([frame[middle] ^ 0x01]) + frame[middle + 1 :]
        elif f.truncate:
            f.truncate -= 1
            frame = frame[:9]
        if f.reorder and self._held is None:
            f.reorder -= 1
            self._held = frame
            return
        data = f.noise + frame
        f.noise = b""
        if self._held is not None:
            data, self._held = data + self._held, None
        if not self._baud_matches():
            data = bytes((b * 7 + 3) & 0xFF for b in data)  # what a UART at the wrong rate makes of it
        if self._write(data):
            self.sent += 1
