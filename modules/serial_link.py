"""Opening a serial port for a hardware backend, with one-line errors that say what to do.

Shared by the ``grbl`` robot backend and the ``serial`` tactile board. The port is opened by path, so a
stable udev name (``/dev/tmw-gantry``, see docs/hardware.md) survives the device being unplugged and
plugged in again under another ``/dev/ttyUSB*`` number.
"""

from __future__ import annotations

import errno
import time

import serial

from tactile_mw.errors import ModuleError

#: What to do when the device node is missing, per common cause.
_MISSING_HINT = (
    "is the device plugged in and powered? list serial devices with `ls /dev/serial/by-id/` "
    "and set the backend's params.port"
)
_PERMISSION_HINT = "add yourself to the dialout group: sudo usermod -aG dialout $USER, then log in again"
_BUSY_HINT = "another program holds it (a serial monitor, ModemManager?); close it and try again"


def describe_open_error(port: str, exc: BaseException) -> str:
    """The one-line message for a failure to open ``port``."""
    code = getattr(exc, "errno", None)
    if isinstance(exc, FileNotFoundError) or code == errno.ENOENT:
        return f"{port}: no such device; {_MISSING_HINT}"
    if isinstance(exc, PermissionError) or code in (errno.EACCES, errno.EPERM):
        return f"{port}: permission denied; {_PERMISSION_HINT}"
    if code == errno.EBUSY:
        return f"{port}: device busy; {_BUSY_HINT}"
    if code in (errno.ENOTTY, errno.EINVAL):
        return f"{port}: not a serial device; set params.port to the controller's tty"
    # pyserial wraps the OSError without its errno in a few paths: recover it from the text.
    text = str(exc)
    if "No such file" in text:
        return f"{port}: no such device; {_MISSING_HINT}"
    if "Permission denied" in text:
        return f"{port}: permission denied; {_PERMISSION_HINT}"
    if "busy" in text.lower():
        return f"{port}: device busy; {_BUSY_HINT}"
    return f"{port}: cannot open: {text}"


def open_port(port: str, baud: int, read_timeout_s: float) -> serial.Serial:
    """Open ``port`` at ``baud`` (8N1, no flow control); :class:`ModuleError` with the fix on failure."""
    try:
        link = serial.Serial(port=port, baudrate=baud, timeout=read_timeout_s, write_timeout=2.0)
    except (OSError, serial.SerialException, ValueError) as exc:
        raise ModuleError(describe_open_error(port, exc)) from None
    return link


def reopen_port(port: str, baud: int, read_timeout_s: float, deadline: float, poll_s: float) -> serial.Serial:
    """Try to open ``port`` until ``deadline`` (monotonic): a USB device comes back after re-enumerating.

    Raises the last open error's :class:`ModuleError` when the deadline passes.
    """
    while True:
        try:
            return open_port(port, baud, read_timeout_s)
        except ModuleError:
            if time.monotonic() >= deadline:
                raise
        time.sleep(poll_s)  # waiting for the kernel to create the device node; nothing to wait on instead
