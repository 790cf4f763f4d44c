"""A serial device's side of a pseudo-terminal, shared by the emulators.

The emulator holds the master end; the backend under test opens the slave by name (or by a stable symlink,
``link``, re-pointed whenever the device comes back, as a udev rule does). Reading the master tells whether
anyone has the slave open (EIO while nobody does), and the master's termios are the slave's, so the baud
rate the host set is visible: a host at another rate than the device's gets garbage, as on a real UART.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import termios
import threading
import time
from pathlib import Path
from typing import Self

BAUD_CODES = {getattr(termios, f"B{b}"): b for b in (9600, 19200, 38400, 57600, 115200, 230400)}


class PtyDevice:
    """Runs ``_run`` on a thread of its own between ``start`` and ``close`` (or as a context manager)."""

    def __init__(self, baud: int, link: Path | None, name: str) -> None:
        self.baud = baud
        self.link = link
        self.lock = threading.Lock()
        self.master: int | None = None
        self.slave_name = ""
        self.slave_open = False
        self.ptys = 0  # how many device nodes it has had (each replug makes a new one)
        self.gone_until = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def _run(self) -> None:
        raise NotImplementedError

    def start(self) -> Self:
        self._new_pty()
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self._close_pty()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def port(self) -> str:
        return str(self.link) if self.link is not None else self.slave_name

    def _new_pty(self) -> None:
        master, slave = os.openpty()
        self.slave_name = os.ttyname(slave)
        os.close(slave)
        flags = fcntl.fcntl(master, fcntl.F_GETFL)
        fcntl.fcntl(master, fcntl.F_SETFL, flags | os.O_NONBLOCK)
        self.master = master
        self.slave_open = False
        self.ptys += 1
        if self.link is not None:
            tmp = self.link.with_name(self.link.name + ".new")
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            tmp.symlink_to(self.slave_name)
            tmp.replace(self.link)

    def _close_pty(self) -> None:
        if self.master is not None:
            os.close(self.master)
            self.master = None

    def unplug(self, seconds: float) -> None:
        """The USB cable out for ``seconds``: the device node goes, then comes back as a new pty."""
        with self.lock:
            self._unplug(time.monotonic(), seconds)

    def _unplug(self, now: float, seconds: float) -> None:
        self._close_pty()
        self.slave_open = False
        self.gone_until = now + seconds
        if self.link is not None:
            with contextlib.suppress(FileNotFoundError):
                self.link.unlink()

    def _plugged(self, now: float) -> bool:
        """Whether the device is there (plugging it back in once its time out is over)."""
        if self.master is None and now >= self.gone_until:
            self._new_pty()
        return self.master is not None

    def _poll(self) -> tuple[bytes, bool]:
        """What the host sent, and whether it has just opened the port."""
        if self.master is None:
            return b"", False
        try:
            data = os.read(self.master, 4096)
        except BlockingIOError:
            data = b""
        except OSError as exc:
            if exc.errno != errno.EIO:
                raise
            self.slave_open = False  # nobody has the slave open
            return b"", False
        just_opened = not self.slave_open
        self.slave_open = True
        return data, just_opened

    def _baud_matches(self) -> bool:
        return self.master is not None and BAUD_CODES.get(termios.tcgetattr(self.master)[5]) == self.baud

    def _write(self, data: bytes) -> bool:
        """Write to the host if it listens; False if nobody has the port open."""
        if self.master is None or not self.slave_open:
            return False
        with contextlib.suppress(BlockingIOError, OSError):
            os.write(self.master, data)
        return True
