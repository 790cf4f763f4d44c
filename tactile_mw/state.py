"""A module's checkpoint: one small JSON document that outlives the module's process.

The launcher gives every module it starts a folder of its own (``tmw run ... --state-dir DIR``) and the
number of times it restarted it (``--restarts N``). A module saves its state there with
:meth:`StateStore.save` and a restarted process of the same module finds it with :meth:`StateStore.load`.
A save is atomic: the document goes to a temporary file in the same folder and is renamed over
``state.json``, so a process killed at any instant (``kill -9``) leaves the previous state or the new one,
whole, and the next process reads the new one as soon as ``save`` has returned. It is made durable on the
disk (fsync of the file and of its folder) on a thread of the store's own, a few milliseconds later, so
that a module saving before every command does not wait for the disk (a save with fsync takes 5-25 ms on
a loaded machine, against 0.1-1 ms without): a power cut may lose the last milliseconds of saves, a crash
of the module nothing. ``StateStore(..., sync_each_save=True)`` fsyncs before ``save`` returns instead.

Without a folder (``tmw run`` by hand, tests) the store keeps the state in memory: saving works, and a new
process starts fresh.
"""

from __future__ import annotations

import json
import logging
import os
import threading
from pathlib import Path
from typing import Any

from tactile_mw.errors import ModuleError
from tactile_mw.files import sync_folder, write_atomically

log = logging.getLogger("tactile_mw.state")

STATE_FILE = "state.json"
#: The background fsync runs this long after a save: off the moment the module acts on what it saved (the
#: publish that follows), and one fsync for the saves of a burst.
SYNC_BEHIND_S = 0.05


class StateStore:
    """The state of one module instance, in ``directory/state.json`` (or in memory when ``None``)."""

    def __init__(
        self, directory: Path | None = None, restarts: int = 0, *, sync_each_save: bool = False
    ) -> None:
        if restarts < 0:
            raise ModuleError(f"restarts must be 0 or more, got {restarts}")
        self.directory = directory
        self.restarts = restarts
        self.saves = 0
        self.sync_each_save = sync_each_save
        self._memory: str | None = None
        self._syncer: _BackgroundSync | None = None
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
        path = self.directory / STATE_FILE
        write_atomically(path, text.encode(), sync=self.sync_each_save, private=True)
        if not self.sync_each_save:
            if self._syncer is None:
                self._syncer = _BackgroundSync(path)
            self._syncer.request()

    def close(self) -> None:
        """Wait until the last save is on the disk; the runtime calls it when the module stops."""
        if self._syncer is not None:
            self._syncer.close()
            self._syncer = None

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


class _BackgroundSync:
    """Puts the latest ``path`` on the disk soon after each save, one fsync for any number of saves."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._wanted = threading.Condition()
        self._pending = False
        self._closing = False
        self._thread = threading.Thread(target=self._run, name="tmw-state-sync", daemon=True)
        self._thread.start()

    def request(self) -> None:
        with self._wanted:
            if not self._pending:
                self._pending = True
                self._wanted.notify()

    def close(self) -> None:
        with self._wanted:
            self._closing = True
            self._wanted.notify()
        self._thread.join(timeout=5.0)

    def _run(self) -> None:
        while True:
            with self._wanted:
                self._wanted.wait_for(lambda: self._pending or self._closing)
                if not self._pending:
                    return
                self._wanted.wait_for(lambda: self._closing, timeout=SYNC_BEHIND_S)
                self._pending = False
            self._sync()

    def _sync(self) -> None:
        try:
            fd = os.open(self.path, os.O_RDONLY)
        except OSError as exc:
            log.warning("cannot put the state %s on the disk: %s", self.path, exc.strerror)
            return
        try:
            os.fsync(fd)
        except OSError as exc:
            log.warning("cannot put the state %s on the disk: %s", self.path, exc.strerror)
        finally:
            os.close(fd)
        sync_folder(self.path.parent)
