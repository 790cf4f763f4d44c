"""Fixtures of the tests against real YARP: a namespace lab with a name server.

Tests marked ``yarp`` need YARP's bindings and tools (``make install-yarp``) and root for a network
namespace. Where those are missing they skip with the reason, unless ``TMW_REQUIRE_YARP=1`` (CI sets
it): then they fail with it, so a CI run without YARP cannot pass quietly.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.yarp.lab import LabError, YarpLab, yarp_unavailable_reason


@pytest.fixture(autouse=True)
def _yarp_available(request: pytest.FixtureRequest) -> None:
    if request.node.get_closest_marker("yarp") is None:
        return
    reason = yarp_unavailable_reason()
    if reason is None:
        return
    if os.environ.get("TMW_REQUIRE_YARP") == "1":
        pytest.fail(f"TMW_REQUIRE_YARP=1 but {reason}", pytrace=False)
    pytest.skip(reason)


@pytest.fixture
def lab(tmp_path: Path) -> Iterator[YarpLab]:
    """A private namespace (no name server yet); every process in it ended by PID, then it is deleted."""
    lab = YarpLab(tmp_path)
    try:
        try:
            lab.make()
        except LabError as exc:
            if os.environ.get("TMW_REQUIRE_YARP") == "1":
                pytest.fail(f"TMW_REQUIRE_YARP=1 but no network namespace: {exc}", pytrace=False)
            pytest.skip(f"network namespaces unavailable here: {exc}")
        yield lab
    finally:
        lab.close()


@pytest.fixture
def yarp_lab(lab: YarpLab) -> YarpLab:
    """The lab with a name server running."""
    lab.yarpserver()
    return lab
