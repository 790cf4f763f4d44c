"""stop_signals: a handler while inside, the previous ones back on every exit, nothing off the main thread."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading

import pytest

from tactile_mw.signals import stop_signals
from tests.conftest import REPO


def test_a_signal_inside_calls_the_handler_and_the_previous_handlers_come_back() -> None:
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    received: list[int] = []
    got = threading.Event()

    def on_signal(signum: int) -> None:
        received.append(signum)
        got.set()

    with stop_signals(on_signal) as installed:
        assert installed
        os.kill(os.getpid(), signal.SIGTERM)
        assert got.wait(5.0)
    assert received == [signal.SIGTERM]
    assert {s: signal.getsignal(s) for s in before} == before


def test_the_previous_handlers_come_back_after_an_error_too() -> None:
    before = signal.getsignal(signal.SIGHUP)
    with pytest.raises(RuntimeError, match="launch failed"), stop_signals(lambda s: None, (signal.SIGHUP,)):
        assert signal.getsignal(signal.SIGHUP) is not before
        raise RuntimeError("launch failed")
    assert signal.getsignal(signal.SIGHUP) is before


def test_off_the_main_thread_nothing_is_installed() -> None:
    before = signal.getsignal(signal.SIGTERM)
    seen: list[object] = []

    def on_thread() -> None:
        with stop_signals(lambda s: None) as installed:
            seen.extend([installed, signal.getsignal(signal.SIGTERM)])

    worker = threading.Thread(target=on_thread)
    worker.start()
    worker.join(timeout=5.0)
    assert seen == [False, before]


# The main thread holds an Event's lock, as it does for a few bytecodes of every Event.wait(), when the
# signal comes; the handler sets that Event. Run in the handler, set() waits for the lock for ever.
HELD_LOCK_AT_THE_SIGNAL = """
import os, signal, threading, time
from tactile_mw.signals import stop_signals
stop = threading.Event()
with stop_signals(lambda signum: stop.set()):
    with stop._cond:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.2)  # the Python-level handler runs here, on this thread, within the lock
    print("set" if stop.wait(10.0) else "not set")
"""


def test_a_signal_that_comes_while_the_main_thread_holds_the_events_lock_still_stops_it() -> None:
    done = subprocess.run(
        [sys.executable, "-c", HELD_LOCK_AT_THE_SIGNAL],
        check=False, cwd=REPO, capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert done.returncode == 0 and done.stdout.strip() == "set", (done.returncode, done.stdout, done.stderr)


def test_a_failing_handler_does_not_stop_the_next_signal_from_being_delivered() -> None:
    received: list[int] = []
    second = threading.Event()

    def on_signal(signum: int) -> None:
        received.append(signum)
        if len(received) == 1:
            raise RuntimeError("the first one fails")
        second.set()

    with stop_signals(on_signal):
        os.kill(os.getpid(), signal.SIGTERM)
        os.kill(os.getpid(), signal.SIGINT)
        assert second.wait(5.0)
    assert received == [signal.SIGTERM, signal.SIGINT]
