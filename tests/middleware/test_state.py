"""A module's checkpoint (tactile_mw.state): atomic, durable saves that a restarted process reads back."""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import pytest

from tactile_mw.errors import ModuleError
from tactile_mw.examples import Ticker, TickerConfig
from tactile_mw.files import atomic_file, write_atomically
from tactile_mw.state import STATE_FILE, StateStore
from tactile_mw.testing import MockRuntime


def test_a_saved_state_is_read_back_by_a_new_store_on_the_same_folder(tmp_path: Path) -> None:
    store = StateStore(tmp_path / "echo")
    assert store.load() is None
    store.save({"next_id": 7, "pose": [1.5, -2.0], "rng": {"state": 2**100}})
    store.save({"next_id": 8, "pose": [1.5, -2.0], "rng": {"state": 2**100 + 1}})
    restarted = StateStore(tmp_path / "echo", restarts=1)
    assert restarted.load() == {"next_id": 8, "pose": [1.5, -2.0], "rng": {"state": 2**100 + 1}}
    assert restarted.restarts == 1 and store.saves == 2
    assert sorted(p.name for p in (tmp_path / "echo").iterdir()) == [STATE_FILE], "a temporary file was left"


def test_a_save_that_fails_leaves_the_previous_state_whole(tmp_path: Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    store = StateStore(tmp_path)
    store.save({"step": 1})

    def refuse(src: str, dst: str) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", refuse)
    with pytest.raises(OSError):
        store.save({"step": 2})
    monkeypatch.undo()
    assert StateStore(tmp_path).load() == {"step": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == [STATE_FILE]


def test_a_state_that_is_not_plain_json_is_refused_with_what_to_do(tmp_path: Path) -> None:
    store = StateStore(tmp_path)
    with pytest.raises(ModuleError, match="plain JSON"):
        store.save({"pose": object()})
    with pytest.raises(ModuleError, match="plain JSON"):
        store.save({"x": float("nan")})
    assert store.load() is None


def test_an_unreadable_state_file_is_logged_and_the_module_starts_fresh(tmp_path: Path, caplog) -> None:  # type: ignore[no-untyped-def]
    (tmp_path / STATE_FILE).write_text('{"next_id": 3')  # cut short by hand
    assert StateStore(tmp_path).load() is None
    assert "starts fresh" in caplog.text


def test_without_a_folder_the_state_lives_in_memory() -> None:
    store = StateStore()
    store.save([1, 2, 3])
    assert store.load() == [1, 2, 3] and store.path is None
    store.clear()
    assert store.load() is None


def test_the_runtime_hands_the_module_its_restored_state_and_restart_count(tmp_path: Path) -> None:
    StateStore(tmp_path).save({"count": 41})
    runtime = MockRuntime(Ticker(TickerConfig()), state=StateStore(tmp_path, restarts=2))
    module = runtime.module
    assert module.restored_state() == {"count": 41} and module.restarts == 2
    module.save_state({"count": 42})
    assert json.loads((tmp_path / STATE_FILE).read_text()) == {"count": 42}
    status = runtime.command("status").data
    assert status["restarts"] == 2 and status["state_saves"] == 1


def test_a_state_folder_that_cannot_be_made_fails_with_the_option_to_change(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(ModuleError, match="--state-dir"):
        StateStore(blocker / "state")


@pytest.mark.parametrize("sync_each_save", [False, True])
def test_every_save_reaches_the_disk_at_once_or_by_close(
    tmp_path: Path, monkeypatch, sync_each_save: bool
) -> None:  # type: ignore[no-untyped-def]
    synced: list[str] = []
    real_fsync = os.fsync

    def counting_fsync(fd: int) -> None:
        synced.append(os.readlink(f"/proc/self/fd/{fd}") if Path("/proc/self/fd").exists() else str(fd))
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", counting_fsync)
    store = StateStore(tmp_path, sync_each_save=sync_each_save)
    store.save({"step": 1})
    if sync_each_save:
        assert len(synced) >= 2, "the file and its folder are synced before save returns"
    store.save({"step": 2})
    store.close()
    if not sync_each_save:
        assert str(tmp_path / STATE_FILE) in synced, "the saved file itself was synced, in the background"
    assert str(tmp_path) in synced, "the folder holding the renamed file was synced"
    assert StateStore(tmp_path).load() == {"step": 2}


def test_user_files_get_the_usual_permissions_and_checkpoints_stay_private(tmp_path: Path) -> None:
    previous = os.umask(0o022)
    try:
        write_atomically(tmp_path / "results.json", b"{}")
        store = StateStore(tmp_path / "state")
        store.save({"step": 1})
        store.close()
        os.umask(0o002)
        write_atomically(tmp_path / "shared.json", b"{}")
    finally:
        os.umask(previous)
    assert stat.S_IMODE((tmp_path / "results.json").stat().st_mode) == 0o644
    assert stat.S_IMODE((tmp_path / "shared.json").stat().st_mode) == 0o664
    assert stat.S_IMODE((tmp_path / "state" / STATE_FILE).stat().st_mode) == 0o600


def test_a_write_that_fails_midway_leaves_the_old_file_and_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "results.json"
    write_atomically(target, b'{"old": true}')
    with pytest.raises(ValueError, match="figure failed"), atomic_file(target) as stream:
        stream.write(b'{"new": ')
        raise ValueError("figure failed")
    assert target.read_bytes() == b'{"old": true}'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.json"]
    with atomic_file(tmp_path / "deeper" / "new.bin", sync=False) as stream:
        stream.write(b"whole")
    assert (tmp_path / "deeper" / "new.bin").read_bytes() == b"whole"
