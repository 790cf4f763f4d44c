"""Stop on Ctrl-C and ``kill``: the one place that installs signal handlers and puts the old ones back.

Every long-running command (``tmw run``, ``launch``, ``record``, ``play``, ``router``, the bridges) and the
module runtime use it::

    stop = threading.Event()
    with stop_signals(lambda signum: stop.set()):
        while not stop.wait(1.0):
            ...

Python lets only the main thread install handlers; elsewhere (a module run on a thread of a test or a
tool) it installs nothing and the caller stops by its own means (``request_stop``, an event).

``on_signal`` runs on a thread of its own, not in the handler. A Python handler runs on the main thread
between two bytecodes, wherever it is, and that can be inside ``Event.wait`` or ``Queue.get`` with their
lock held: an ``Event.set`` or ``Queue.put`` there waits for a lock its own thread holds, for ever. A
recorder hung that way now and then when its launcher died. The handler only writes the signal's
number into a pipe (no lock); the thread reads it and calls ``on_signal``.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Any

log = logging.getLogger(__name__)

#: What stops a process politely: Ctrl-C and ``kill`` (the launcher's stop).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: How long leaving the context waits for a signal received just before to be handed to ``on_signal``.
DELIVERY_JOIN_S = 2.0


@contextmanager
def stop_signals(
    on_signal: Callable[[int], None], signals: tuple[signal.Signals, ...] = STOP_SIGNALS
) -> Iterator[bool]:
    """Call ``on_signal(signum)`` for each of ``signals`` while inside; the previous handlers are back on
    exit, however it exits. Yields whether the handlers are installed (False off the main thread).

    ``on_signal`` runs on the delivery thread (module docstring): keep it short and thread-safe (set an
    event, put on a queue)."""
    if threading.current_thread() is not threading.main_thread():
        yield False
        return

    read_end, write_end = os.pipe()
    # A full pipe (signals faster than they are handled) drops a repeat rather than block the handler.
    os.set_blocking(write_end, False)

    def deliver() -> None:
        while data := os.read(read_end, 64):  # empty once the write end is closed: the context is over
            for number in data:
                try:
                    on_signal(number)
                except Exception:  # the next signal must still be delivered
                    log.exception("handling signal %d failed", number)

    delivery = threading.Thread(target=deliver, name="tmw-signals", daemon=True)
    delivery.start()

    def handler(signum: int, frame: FrameType | None) -> None:
        with contextlib.suppress(OSError):  # a full pipe: this signal is already on its way
            os.write(write_end, bytes([signum]))

    previous: dict[int, Any] = {}
    try:
        for stop_signal in signals:
            previous[stop_signal] = signal.signal(stop_signal, handler)
        yield True
    finally:
        for number, old in previous.items():
            signal.signal(number, old)
        os.close(write_end)
        delivery.join(timeout=DELIVERY_JOIN_S)  # a signal received just before is still delivered
        if not delivery.is_alive():  # else it still reads the pipe: leave it open for it
            os.close(read_end)
