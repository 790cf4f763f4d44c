"""Large messages between two processes on one host, with shared memory on (the local fast path) and off
(the network path, the fallback): both arrive intact, and only the first travels in shared memory.

Zenoh makes its shared-memory pool when a session first needs it ("lazy"): the first large messages of a
session may take the network while it is made, so the test sends a few and looks at the last."""

from __future__ import annotations

import json
import subprocess
import sys
import time
import uuid
from typing import Any

import numpy as np
import pytest

from tactile_mw.network import NetworkConfig
from tactile_mw.node import Node
from tactile_mw.ports import COMMAND
from tests.conftest import REPO, free_port
from tests.middleware._shm_peer import IMAGE_SHAPE, ShmImage, digest

IMAGES = 6
MATCH_TIMEOUT_S = 30.0


def _line(proc: subprocess.Popen[str]) -> dict[str, Any]:
    assert proc.stdout is not None
    line = proc.stdout.readline()  # every wait of the reader is bounded: this returns
    if not line:
        raise AssertionError(f"the reader exited: {proc.stderr.read() if proc.stderr else ''}")
    answer: dict[str, Any] = json.loads(line)
    assert "error" not in answer, answer
    return answer


def _send_images(reader_shm: bool, writer_shm: bool) -> tuple[list[dict[str, Any]], list[str]]:
    """IMAGES images from this process to a reader process; what the reader saw, and what was sent."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    namespace = f"shm{uuid.uuid4().hex[:8]}"
    reader = subprocess.Popen(
        [sys.executable, "-m", "tests.middleware._shm_peer", endpoint, namespace, str(int(reader_shm)),
         str(IMAGES)],
        cwd=REPO, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert _line(reader) == {"ready": True}
        network = NetworkConfig(
            mode="peer", listen=[], connect=[endpoint], namespace=namespace, shared_memory=writer_shm
        )
        rng = np.random.default_rng(5)
        sent = []
        with Node("shm-writer", network) as node:
            pub = node.publisher("/image", ShmImage, COMMAND)
            deadline = time.monotonic() + MATCH_TIMEOUT_S
            while not pub.has_subscribers:
                assert time.monotonic() < deadline, "the reader's port never matched"
                time.sleep(0.01)
            seen = []
            for _ in range(IMAGES):
                pixels = rng.integers(0, 256, IMAGE_SHAPE, dtype=np.uint8)
                sent.append(digest(pixels))
                pub.publish(ShmImage(pixels=pixels))
                seen.append(_line(reader))  # one at a time: each is read before the next is sent
        return seen, sent
    finally:
        try:
            reader.communicate(input="\n", timeout=20)
        except subprocess.TimeoutExpired:
            reader.kill()
            reader.communicate(timeout=5)


@pytest.mark.slow
def test_a_large_message_travels_in_shared_memory_and_arrives_intact() -> None:
    seen, sent = _send_images(reader_shm=True, writer_shm=True)
    assert [s["sha256"] for s in seen] == sent
    assert [s["seq"] for s in seen] == list(range(1, IMAGES + 1))
    assert seen[-1]["shm"] is True, seen


@pytest.mark.slow
@pytest.mark.parametrize("off", ["reader", "writer"])
def test_with_shared_memory_off_on_either_side_large_messages_take_the_network(off: str) -> None:
    seen, sent = _send_images(reader_shm=off != "reader", writer_shm=off != "writer")
    assert [s["sha256"] for s in seen] == sent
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
