"""Files written atomically: a reader (or the next process after a ``kill -9``) finds the old file or the
whole new one, never half of it.

One writer for the whole project: module checkpoints (:mod:`tactile_mw.state`), results, recovered
recordings, datasets and figures::

    with atomic_file(path) as stream:     # a temporary file in the same folder
        np.savez_compressed(stream, **arrays)
    # renamed over ``path`` here; on an error the temporary file is removed and ``path`` is untouched
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO


@contextmanager
def atomic_file(path: Path, *, sync: bool = True, private: bool = False) -> Iterator[BinaryIO]:
    """A binary stream whose content replaces ``path`` in one rename when the block ends without error.

    With ``sync`` the file is on the disk once the block has ended (fsync of the file, rename, fsync of the
    folder). The file gets the permissions of any file the user makes (``0666 & ~umask``, 0644 usually), as
    results are read by other tools and people; ``private`` keeps it to its owner (0600), as for
    checkpoints. The folder is made if missing.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        if not private:
            os.fchmod(fd, 0o666 & ~current_umask())  # mkstemp makes it 0600
        with os.fdopen(fd, "wb") as handle:
            yield handle
            if sync:
                handle.flush()
                os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    if sync:
        sync_folder(path.parent)


def write_atomically(path: Path, data: bytes, *, sync: bool = True, private: bool = False) -> None:
    """Write ``data`` to ``path`` through :func:`atomic_file`."""
    with atomic_file(path, sync=sync, private=private) as stream:
        stream.write(data)


def current_umask() -> int:
    """The process's umask, read without changing it where the system says it (Linux /proc)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)  # elsewhere: set and restore, the only portable way to read it
    os.umask(mask)
    return mask


def sync_folder(directory: Path) -> None:
    """Put ``directory``'s entries on the disk: a rename is durable only once its folder is."""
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
