"""Large messages between two processes on one host, with shared memory on (the local fast path) and off
(the network path, the fallback): both arrive intact, and only the first travels in shared memory.

Zenoh makes a session's shared-memory pool when it first needs it, on a thread of its own: the large
messages a session sends while the pool is being made (15 ms or so, longer on a loaded machine) take the
network. So the writer sends until the first one arrives in shared memory, and then a few more; with
shared memory off it sends for a while longer than the pool could take to be made."""

from __future__ import annotations

import json
import subprocess
import sys
import time
import uuid
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from tactile_mw.network import NetworkConfig
from tactile_mw.node import Node
from tactile_mw.ports import COMMAND
from tests.conftest import REPO, free_port
from tests.middleware._shm_peer import IMAGE_SHAPE, ShmImage, digest

MATCH_TIMEOUT_S = 30.0
#: Bounds of every exchange: images, and seconds.
MAX_IMAGES = 2000
MAX_S = 30.0
#: Sent after the first image that came in shared memory: each must come in it too.
AFTER_FIRST = 5
#: With shared memory off, images are sent for this long (far longer than a pool takes to be made).
OFF_FOR_S = 0.5

Seen = list[dict[str, Any]]


def _line(proc: subprocess.Popen[str]) -> dict[str, Any]:
    assert proc.stdout is not None
    line = proc.stdout.readline()  # every wait of the reader is bounded: this returns
    if not line:
        raise AssertionError(f"the reader exited: {proc.stderr.read() if proc.stderr else ''}")
    answer: dict[str, Any] = json.loads(line)
    assert "error" not in answer, answer
    return answer


def _send_images(
    reader_shm: bool, writer_shm: bool, enough: Callable[[Seen, float], bool]
) -> tuple[Seen, list[str]]:
    """Images from this process to a reader process, one at a time, until ``enough(seen, seconds)``; what
    the reader saw, and what was sent."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    namespace = f"shm{uuid.uuid4().hex[:8]}"
    reader = subprocess.Popen(
        [sys.executable, "-m", "tests.middleware._shm_peer", endpoint, namespace, str(int(reader_shm))],
        cwd=REPO, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert reader.stdin is not None
    try:
        assert _line(reader) == {"ready": True}
        network = NetworkConfig(
            mode="peer", listen=[], connect=[endpoint], namespace=namespace, shared_memory=writer_shm
        )
        rng = np.random.default_rng(5)
        sent: list[str] = []
        seen: Seen = []
        with Node("shm-writer", network) as node:
            pub = node.publisher("/image", ShmImage, COMMAND)
            deadline = time.monotonic() + MATCH_TIMEOUT_S
            while not pub.has_subscribers:
                assert time.monotonic() < deadline, "the reader's port never matched"
                time.sleep(0.01)
            started = time.monotonic()
            while not enough(seen, time.monotonic() - started):
                assert len(seen) < MAX_IMAGES and time.monotonic() - started < MAX_S, seen[-AFTER_FIRST:]
                pixels = rng.integers(0, 256, IMAGE_SHAPE, dtype=np.uint8)
                sent.append(digest(pixels))
                reader.stdin.write("next\n")
                reader.stdin.flush()
                pub.publish(ShmImage(pixels=pixels))
                seen.append(_line(reader))  # one at a time: each is read before the next is sent
        return seen, sent
    finally:
        try:
            reader.communicate(input="\n", timeout=20)
        except subprocess.TimeoutExpired:
            reader.kill()
            reader.communicate(timeout=5)


def _first_in_shared_memory(seen: Seen) -> int | None:
    return next((i for i, s in enumerate(seen) if s["shm"]), None)


def _past_the_first_in_shared_memory(seen: Seen, _: float) -> bool:
    first = _first_in_shared_memory(seen)
    return first is not None and len(seen) > first + AFTER_FIRST


def _for_a_while(seen: Seen, seconds: float) -> bool:
    return seconds >= OFF_FOR_S


@pytest.mark.slow
def test_a_large_message_travels_in_shared_memory_and_arrives_intact() -> None:
    seen, sent = _send_images(reader_shm=True, writer_shm=True, enough=_past_the_first_in_shared_memory)
    assert [s["sha256"] for s in seen] == sent
    assert [s["seq"] for s in seen] == list(range(1, len(sent) + 1))
    first = _first_in_shared_memory(seen)
    assert first is not None
    # Once the pool is made, every large message takes it.
    assert all(s["shm"] is True for s in seen[first:]), seen[first:]


@pytest.mark.slow
@pytest.mark.parametrize("off", ["reader", "writer"])
def test_with_shared_memory_off_on_either_side_large_messages_take_the_network(off: str) -> None:
    seen, sent = _send_images(reader_shm=off != "reader", writer_shm=off != "writer", enough=_for_a_while)
    assert [s["sha256"] for s in seen] == sent
    assert len(seen) > AFTER_FIRST
    assert all(s["shm"] is False for s in seen), seen


def test_the_switch_reaches_zenohs_config() -> None:
    on = json.loads(NetworkConfig().to_zenoh().get_json("transport/shared_memory"))
    off = json.loads(NetworkConfig(shared_memory=False).to_zenoh().get_json("transport/shared_memory"))
    assert on["enabled"] is True and on["transport_optimization"]["enabled"] is True
    # Queries stay on the network: shared-memory-promoted queries were seen dropped under load.
    assert on["transport_optimization"]["messages"] == ["put"]
    assert on["transport_optimization"]["message_size_threshold"] == 3072
    assert off["enabled"] is False
    small = NetworkConfig(shared_memory_threshold_bytes=100_000).to_zenoh()
    assert (
        json.loads(small.get_json("transport/shared_memory/transport_optimization/message_size_threshold"))
        == 100_000
    )
