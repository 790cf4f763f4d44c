"""Large frames come from reused heap memory, not fresh pages: the page faults of a process making and
dropping 300 KB frames, with ``network.keep_large_buffers`` on (the default) and off.

Each case runs in a process of its own: the allocator's thresholds belong to the whole process, and a
glibc process adjusts them by itself as it goes, so only a fresh one shows what a module meets."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from tactile_mw.network import NetworkConfig
from tests.conftest import REPO

FRAMES = 200

# Opens a peer session (nothing to connect to), then makes and drops FRAMES frames of 300 KB the way an
# encoder does (a concatenation: two large buffers alive at once, the frame dropped once sent), and
# counts page faults.
PROBE = """
import json, resource, sys
from tactile_mw.network import NetworkConfig, open_session
from tactile_mw import large_messages
keep = sys.argv[1] == "1"
session = open_session(NetworkConfig(mode="peer", connect=[], keep_large_buffers=keep))
try:
    base, tag = bytes(307_361), bytes(8)
    def send():
        return len(base[:-8] + tag)
    for _ in range(20):
        send()
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(int(sys.argv[2])):
        send()
    after = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    print(json.dumps({"faults": after - before, "tuned": large_messages.large_buffers_kept()}))
finally:
    session.close()
"""


def _probe(keep: bool, env: dict[str, str] | None = None) -> dict[str, int]:
    done = subprocess.run(
        [sys.executable, "-c", PROBE, str(int(keep)), str(FRAMES)],
        check=False, cwd=REPO, capture_output=True, text=True, timeout=60, env=env,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    result: dict[str, int] = json.loads(done.stdout.strip().splitlines()[-1])
    return result


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's allocator")
def test_large_frames_reuse_memory_instead_of_faulting_fresh_pages() -> None:
    kept, returned = _probe(keep=True), _probe(keep=False)
    assert kept["tuned"] and not returned["tuned"]
    # Returned to the kernel, every frame faults its ~75 pages back in; kept, almost none is faulted.
    assert returned["faults"] > 20 * FRAMES, returned
    assert kept["faults"] < FRAMES / 2, kept


def test_a_users_own_allocator_settings_win() -> None:
    env = dict(os.environ, MALLOC_TRIM_THRESHOLD_=str(1 << 20))
    assert _probe(keep=True, env=env)["tuned"] is False


def test_the_switch_is_on_by_default_and_refuses_a_non_boolean() -> None:
    assert NetworkConfig().keep_large_buffers is True
    with pytest.raises(ValueError, match="keep_large_buffers"):
        NetworkConfig(keep_large_buffers="sometimes")  # type: ignore[arg-type]
