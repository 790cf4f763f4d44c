"""A module's checkpoint: one small JSON document that outlives the module's process.

The launcher gives every module it starts a folder of its own (``tmw run ... --state-dir DIR``) and the
number of times it restarted it (``--restarts N``). A module saves its state there with
:meth:`StateStore.save` and a restarted process of the same module finds it with :meth:`StateStore.load`.
A save is atomic and durable: the document goes to a temporary file in the same folder, is flushed to the
disk (fsync), renamed over ``state.json`` and the folder is synced, so after a crash at any instant the
file is either the previous state or the new one, whole.

Without a folder (``tmw run`` by hand, tests) the store keeps the state in memory: saving works, and a new
process starts fresh.
"""

from __future__ import annotations

import json
import logging
import os
import tempfile
from pathlib import Path
from typing import Any

from tactile_mw.errors import ModuleError

log = logging.getLogger("tactile_mw.state")

STATE_FILE = "state.json"


class StateStore:
    """The state of one module instance, in ``directory/state.json`` (or in memory when ``None``)."""

    def __init__(self, directory: Path | None = None, restarts: int = 0) -> None:
        if restarts < 0:
            raise ModuleError(f"restarts must be 0 or more, got {restarts}")
        self.directory = directory
        self.restarts = restarts
        self.saves = 0
        self._memory: str | None = None
        if directory is not None:
            try:
                directory.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise ModuleError(
                    f"cannot use {directory} as the state folder ({exc.strerror}); "
                    "pass a writable --state-dir"
                ) from None

    @property
    def path(self) -> Path | None:
        return self.directory / STATE_FILE if self.directory is not None else None

    def save(self, state: Any) -> None:
        """Replace the saved state by ``state`` (anything ``json.dumps`` takes), atomically and durably."""
        try:
            text = json.dumps(state, allow_nan=False, separators=(",", ":"))
        except (TypeError, ValueError) as exc:
            raise ModuleError(f"a module state must be plain JSON (dict, list, number, str): {exc}") from None
        self.saves += 1
        if self.directory is None:
            self._memory = text
            return
        write_atomically(self.directory / STATE_FILE, text.encode())

    def load(self) -> Any | None:
        """The last saved state, or ``None`` when nothing was saved (or the file is unreadable, logged)."""
        if self.directory is None:
            return json.loads(self._memory) if self._memory is not None else None
        path = self.directory / STATE_FILE
        try:
            return json.loads(path.read_text())
        except FileNotFoundError:
            return None
        except (OSError, ValueError) as exc:
            # Cannot happen through save(); a file edited or truncated by hand. Start fresh, and say so.
            log.error("ignoring the saved state %s (%s); the module starts fresh", path, exc)
            return None

    def clear(self) -> None:
        """Forget the saved state (the next process of the module starts fresh)."""
        self._memory = None
        if self.directory is not None:
            (self.directory / STATE_FILE).unlink(missing_ok=True)


def write_atomically(path: Path, data: bytes) -> None:
    """Write ``data`` so that ``path`` is either the old file or the whole new one, never half of it, and
    the new one once this returns (fsync of the file, rename, fsync of the folder)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _sync_folder(path.parent)


def _sync_folder(directory: Path) -> None:
    # The rename is durable only once the folder's entry is on the disk too.
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return  # a platform without directory handles (Windows): the rename is as durable as it gets
    try:
        os.fsync(fd)
    except OSError:
        pass  # some file systems refuse fsync on folders; the rename itself is still atomic
    finally:
        os.close(fd)
