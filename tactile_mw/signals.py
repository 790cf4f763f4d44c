"""Stop on Ctrl-C and ``kill``: the one place that installs signal handlers and puts the old ones back.

Every long-running command (``tmw run``, ``launch``, ``record``, ``play``, ``router``, the bridges) and the
module runtime use it::

    stop = threading.Event()
    with stop_signals(lambda signum: stop.set()):
        while not stop.wait(1.0):
            ...

Python lets only the main thread install handlers; elsewhere (a module run on a thread of a test or a
tool) it installs nothing and the caller stops by its own means (``request_stop``, an event).
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Any

#: What stops a process politely: Ctrl-C and ``kill`` (the launcher's stop).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextmanager
def stop_signals(
    on_signal: Callable[[int], None], signals: tuple[signal.Signals, ...] = STOP_SIGNALS
) -> Iterator[bool]:
    """Call ``on_signal(signum)`` for each of ``signals`` while inside; the previous handlers are back on
    exit, however it exits. Yields whether the handlers are installed (False off the main thread).

    ``on_signal`` runs between two bytecodes of the main thread: keep it short (set an event, put on a
    queue)."""
    if threading.current_thread() is not threading.main_thread():
        yield False
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        on_signal(signum)

    previous: dict[int, Any] = {}
    try:
        for stop_signal in signals:
            previous[stop_signal] = signal.signal(stop_signal, handler)
        yield True
    finally:
        for number, old in previous.items():
            signal.signal(number, old)
