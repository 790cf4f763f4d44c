"""stop_signals: a handler while inside, the previous ones back on every exit, nothing off the main thread."""

from __future__ import annotations

import os
import signal
import threading

import pytest

from tactile_mw.signals import stop_signals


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
