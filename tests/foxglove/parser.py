"""Foxglove's own channel parser, run by node: installed from tests/foxglove/package-lock.json into a cache.

The cache folder is ``$TMW_NODE_CACHE`` (default ``~/.cache/tactile-mw``)``/foxglove-parser-<lock hash>``:
installed once per lockfile, with ``npm ci``, by the first test that needs it. Without node and npm the
tests that need them fail with what to install.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
INSTALL_TIMEOUT_S = 600


def cache_dir() -> Path:
    lock = (HERE / "package-lock.json").read_bytes() + (HERE / "package.json").read_bytes()
    root = Path(os.environ.get("TMW_NODE_CACHE") or Path.home() / ".cache" / "tactile-mw")
    return root / f"foxglove-parser-{hashlib.sha256(lock).hexdigest()[:12]}"


def install() -> Path:
    """The folder holding the installed parser; installs it on first use. Raises RuntimeError if it cannot."""
    node, npm = shutil.which("node"), shutil.which("npm")
    if node is None or npm is None:
        raise RuntimeError(
            "the Foxglove parser tests need node (>= 18) and npm on PATH: "
            "install them (e.g. apt-get install nodejs npm) and run the tests again"
        )
    target = cache_dir()
    stamp = target / ".installed"
    if not stamp.is_file():
        target.mkdir(parents=True, exist_ok=True)
        for name in ("package.json", "package-lock.json"):
            shutil.copy(HERE / name, target / name)
        done = subprocess.run(
            [npm, "ci", "--ignore-scripts", "--no-audit", "--no-fund", "--loglevel=error"],
            cwd=target,
            capture_output=True,
            text=True,
            timeout=INSTALL_TIMEOUT_S,
            check=False,
        )
        if done.returncode != 0:
            raise RuntimeError(f"npm ci in {target} failed:\n{done.stdout}\n{done.stderr}")
        stamp.write_text("ok\n")
    shutil.copy(HERE / "parse_channels.cjs", target / "parse_channels.cjs")
    return target


def parse_channels(folder: Path, channels: list[dict[str, Any]], scratch: Path) -> list[dict[str, Any]]:
    """Run Foxglove's parseChannel over ``channels`` (see parse_channels.cjs); one result per channel."""
    request = scratch / "channels.json"
    request.write_text(json.dumps(channels))
    done = subprocess.run(
        ["node", str(folder / "parse_channels.cjs"), str(request)],
        cwd=folder,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    if done.returncode != 0:
        raise RuntimeError(f"node parse_channels.cjs failed:\n{done.stderr}")
    results: list[dict[str, Any]] = json.loads(done.stdout)
    return results
