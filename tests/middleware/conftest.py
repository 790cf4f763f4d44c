"""Fixtures of the middleware tests."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest

from tactile_mw import messages
from tests.conftest import LaunchedApp


@pytest.fixture(params=["compiled", "python"])
def hot_path(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Runs a test on the compiled hot path and again on the pure-Python one: ports made in the test
    take whichever is chosen, and both must behave alike."""
    if request.param == "python":
        monkeypatch.setattr(messages, "COMPILED", None)
    elif messages.COMPILED is None:
        pytest.skip("tactile_mw._fast is not built (test_fast_path says why)")
    return str(request.param)


@pytest.fixture
def launched() -> Iterator[Callable[..., LaunchedApp]]:
    """``start(ARGS...)``: a `tmw launch ARGS` process, ended (with what it started) after the test."""
    apps: list[LaunchedApp] = []

    def start(*args: str) -> LaunchedApp:
        app = LaunchedApp(*args)
        apps.append(app)
        return app

    yield start
    for app in apps:
        app.end()
