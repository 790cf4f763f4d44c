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

import contextlib
import errno
import fcntl
import os
import termios
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from modules.tactile_sensor.serial_board import encode_frame
from tests.hardware.grbl_emulator import BAUD_CODES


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


class BoardEmulator:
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
        self.source = source
        self.rate_hz = rate_hz
        self.time_scale = time_scale
        self.baud = baud
        self.value_type = value_type
        self.link = link
        self.faults = BoardFaults()
        self.lock = threading.Lock()
        self.sequence = 0
        self.sent = 0  # frames written, good or not
        self.master: int | None = None
        self.slave_name = ""
        self.slave_open = False
        self.gone_until = 0.0
        self._held: bytes | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="board-emulator", daemon=True)

    @property
    def port(self) -> str:
        return str(self.link) if self.link is not None else self.slave_name

    def start(self) -> BoardEmulator:
        self._new_pty()
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        if self.master is not None:
            os.close(self.master)
            self.master = None

    def _new_pty(self) -> None:
        master, slave = os.openpty()
        self.slave_name = os.ttyname(slave)
        os.close(slave)
        flags = fcntl.fcntl(master, fcntl.F_GETFL)
        fcntl.fcntl(master, fcntl.F_SETFL, flags | os.O_NONBLOCK)
        self.master = master
        self.slave_open = False
        if self.link is not None:
            tmp = self.link.with_name(self.link.name + ".new")
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            tmp.symlink_to(self.slave_name)
            tmp.replace(self.link)

    def unplug(self, seconds: float) -> None:
        with self.lock:
            if self.master is not None:
                os.close(self.master)
            self.master = None
            self.gone_until = time.monotonic() + seconds
            if self.link is not None:
                with contextlib.suppress(FileNotFoundError):
                    self.link.unlink()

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
                if self.master is None:
                    if now >= self.gone_until:
                        self._new_pty()
                    continue
                self._check_open()
                values = self.source.frame((now - began) * self.time_scale)
                self._emit(encode_frame(self.sequence, values, self.value_type))
                self.sequence = (self.sequence + 1) & 0xFFFF

    def _check_open(self) -> None:
        assert self.master is not None
        try:
            os.read(self.master, 4096)  # the board ignores what the host sends
            self.slave_open = True
        except BlockingIOError:
            self.slave_open = True
        except OSError as exc:
            if exc.errno != errno.EIO:
                raise
            self.slave_open = False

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
        self._write(data)

    def _write(self, data: bytes) -> None:
        if self.master is None or not self.slave_open:
            return
        speed = termios.tcgetattr(self.master)[5]
        if BAUD_CODES.get(speed) != self.baud:
            data = bytes((b * 7 + 3) & 0xFF for b in data)  # what a UART at the wrong rate makes of it
        self.sent += 1
        with contextlib.suppress(BlockingIOError, OSError):
            os.write(self.master, data)
