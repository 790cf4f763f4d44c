"""The reading process of tests/middleware/test_shared_memory.py.

``python -m tests.middleware._shm_peer LISTEN NAMESPACE SHARED_MEMORY(0|1)``: a peer listening on LISTEN
with shared memory on or off reads ``ShmImage`` messages on ``/image`` through a tactile-mw port, one for
each line the writer sends on stdin, and prints one JSON line per message: its seq, the SHA-256 of its
pixels, and whether the sample came in a shared-memory buffer (seen by a raw subscriber on the same key).
It prints ``{"ready": true}`` first and leaves on an empty line or at the end of its stdin, or after
READ_TIMEOUT_S without a message.
"""

from __future__ import annotations

import hashlib
import json
import sys
import threading
from typing import Annotated

import numpy as np
import zenoh

from tactile_mw.errors import ReadTimeout
from tactile_mw.messages import Array, Message
from tactile_mw.network import NetworkConfig
from tactile_mw.node import Node
from tactile_mw.ports import Fifo

READ_TIMEOUT_S = 30.0
IMAGE_SHAPE = (480, 640)


class ShmImage(Message):
    """A large message: a 640 x 480 uint8 image, 300 KB, far above the shared-memory threshold."""

    schema_name = "tests.ShmImage"
    pixels: Annotated[np.ndarray, Array("uint8", IMAGE_SHAPE)]


def digest(pixels: np.ndarray) -> str:
    return hashlib.sha256(pixels.tobytes()).hexdigest()


def main(argv: list[str]) -> int:
    listen, namespace, shared = argv[0], argv[1], argv[2] == "1"
    network = NetworkConfig(
        mode="peer", listen=[listen], connect=[], namespace=namespace, shared_memory=shared
    )
    via_shm: dict[int, bool] = {}
    noted = threading.Condition()

    def note(sample: zenoh.Sample) -> None:
        seq = int.from_bytes(sample.payload.to_bytes()[8:16], "little")
        with noted:
            via_shm[seq] = sample.payload.as_shm() is not None
            noted.notify_all()

    with Node("shm-reader", network) as node:
        port = node.subscriber("/image", ShmImage, Fifo(depth=16))
        node.session.declare_subscriber(node.key("/image"), note)
        print(json.dumps({"ready": True}), flush=True)
        # The writer decides how many: it sends until it has seen what it waits for.
        while sys.stdin.readline().strip():
            try:
                msg = port.read(timeout=READ_TIMEOUT_S)
            except ReadTimeout:
                print(json.dumps({"error": f"no image within {READ_TIMEOUT_S} s"}), flush=True)
                return 1
            seq = msg.seq
            with noted:  # the raw subscriber may hear of it a moment after the port
                noted.wait_for(lambda seq=seq: seq in via_shm, timeout=READ_TIMEOUT_S)  # type: ignore[misc]
                shm = via_shm.get(seq)
            print(json.dumps({"seq": msg.seq, "sha256": digest(msg.pixels), "shm": shm}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
