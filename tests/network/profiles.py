"""The shipped profiles of configs/network/, with the certificate folder moved to a test's own."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from tactile_mw.certs import create_bundle
from tests.conftest import REPO

PROFILES = REPO / "configs" / "network"
DEPLOYED_CERTS = "/etc/tmw/certs"


def make_certs(folder: Path) -> Path:
    """The files the secured profiles name, as the docs make them: router=10.77.0.1, controller, robot."""
    create_bundle(folder, ["router=10.77.0.1", "controller", "robot"], ["controller", "robot"])
    return folder


def profile_text(name: str, certs: Path | None = None) -> str:
    """A shipped profile's text; with ``certs``, its /etc/tmw/certs paths point there instead."""
    text = (PROFILES / name).read_text()
    if certs is not None:
        text = text.replace(DEPLOYED_CERTS, str(certs.resolve()))
    return text


def profile(name: str, certs: Path | None = None) -> dict[str, Any]:
    data = yaml.safe_load(profile_text(name, certs))
    assert isinstance(data, dict)
    return data


def write_profile(folder: Path, name: str, certs: Path | None = None, **changes: Any) -> Path:
    """A copy of a shipped profile in ``folder``, certificates moved and top-level keys changed."""
    data = profile(name, certs)
    data.update(changes)
    path = folder / name
    path.write_text(yaml.safe_dump(data))
    return path
