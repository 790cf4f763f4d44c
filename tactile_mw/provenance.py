"""What a recording says about where it came from: MCAP metadata records (name -> string map).

``tmw record`` always writes ``tactile-mw`` (version, git revision of the installed source when it is a
git checkout, the command line, host); ``tmw launch --record`` adds, through ``tmw record --metadata``,
``application`` (the application file's text, path, host, ``--set`` overrides) and ``parameters`` (each
parameter after overrides, as JSON). Foxglove shows them in its metadata panel;
``mcap info`` / ``make_reader(...).iter_metadata()`` read them.
"""

from __future__ import annotations

import json
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any

import tactile_mw
from tactile_mw.errors import ConfigError

BUILD_RECORD = "tactile-mw"


def git_revision(where: Path | None = None) -> str:
    """The git commit of the source tree holding ``where`` (the package), with ``-dirty`` for local
    changes; ``unknown`` when it is not a git checkout or git is missing."""
    folder = where or Path(tactile_mw.__file__).resolve().parent
    try:
        head = subprocess.run(
            ["git", "-C", str(folder), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
        if head.returncode != 0:
            return "unknown"
        status = subprocess.run(
            ["git", "-C", str(folder), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"
    dirty = "-dirty" if status.returncode == 0 and status.stdout.strip() else ""
    return head.stdout.strip() + dirty


def build_info(command: list[str] | None = None) -> dict[str, str]:
    return {
        "version": tactile_mw.__version__,
        "git_revision": git_revision(),
        "command": " ".join(command if command is not None else sys.argv),
        "host": platform.node(),
        "python": platform.python_version(),
    }


def as_strings(record: dict[str, Any]) -> dict[str, str]:
    """MCAP metadata holds strings: other values go as JSON."""
    return {str(k): v if isinstance(v, str) else json.dumps(v, sort_keys=True) for k, v in record.items()}


def read_metadata_file(path: Path) -> dict[str, dict[str, str]]:
    """``{record name: {key: value}}`` from a JSON file (``tmw record --metadata``); a clear error if not."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ConfigError(f"--metadata {path}: cannot read a JSON object from it ({exc})") from None
    if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
        raise ConfigError(
            f'--metadata {path}: needs a JSON object of records, e.g. {{"run": {{"key": "v"}}}}'
        )
    return {str(name): as_strings(record) for name, record in data.items()}
