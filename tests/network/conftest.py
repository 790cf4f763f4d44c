"""Fixtures for tests across network namespaces: a two-host lab, and test certificates."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.network.lab import Lab, NetnsUnavailable, netns_unavailable_reason


def _lab(tmp_path: Path, hosts: tuple[str, ...]) -> Iterator[Lab]:
    reason = netns_unavailable_reason()
    if reason is not None:
        pytest.skip(reason)
    lab = Lab(tmp_path, hosts)
    try:
        try:
            lab.make()
        except NetnsUnavailable as exc:
            pytest.skip(f"network namespaces unavailable here: {exc}")
        yield lab
    finally:
        lab.close()


@pytest.fixture
def lab(tmp_path: Path) -> Iterator[Lab]:
    """Hosts A (10.77.0.1) and B (10.77.0.2) as namespaces; skipped only where namespaces cannot work."""
    yield from _lab(tmp_path, ("A", "B"))


@pytest.fixture
def lab3(tmp_path: Path) -> Iterator[Lab]:
    """Hosts A, B and C (10.77.0.1-3) as namespaces on one bridge; skipped where namespaces cannot work."""
    yield from _lab(tmp_path, ("A", "B", "C"))
