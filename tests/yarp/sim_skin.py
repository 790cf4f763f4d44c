"""The iCub skin played by the synthetic fingertip: the simulated world's taps as a real YARP skin port.

``python -m tests.yarp.sim_skin --connect ENDPOINT --namespace NS`` subscribes to ``/sim_world/skin`` (the
perception library's synthetic fingertip, rendered by the world for each tap) and streams each tap, frame by
frame, as 192-value compensated hand vectors (the index fingertip at 0-11) on a YARP ``BufferedPort<Vector>``
(``--port``), with rest frames between taps: what the yarp sensor backend reads from a real hand. A tap's
frames go out back to back, faster than the real 50 Hz, so a whole contour takes a minute, not ten. Prints ``{"event": "ready"}``.
"""

from __future__ import annotations

import argparse
import queue
import sys
import time
from typing import Any

import numpy as np
import yarp

from modules.messages import SkinTap
from tactile_mw.errors import NetworkError
from tactile_mw.network import NetworkConfig
from tactile_mw.node import Node
from tactile_mw.ports import Fifo
from tests.yarp.lines import say

MAX_LIFETIME_S = 600.0
MAX_START_S = 60.0
HAND = 192
REST_RATE_HZ = 50.0


def write_frame(port: Any, frame: np.ndarray) -> None:
    """One hand vector on ``port``, the index fingertip's taxels at 0-11; waits until it is sent."""
    vector = port.prepare()
    vector.resize(HAND, 0.0)
    vector.zero()
    for i, value in enumerate(frame):
        vector[i] = float(value)
    port.writeStrict()


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--port", default="/icub/skin/right_hand_comp")
    parser.add_argument("--connect", required=True)
    parser.add_argument("--namespace", required=True)
    args = parser.parse_args()
    yarp.Network.init()
    port = yarp.BufferedPortVector()
    if not port.open(args.port):
        say(event="error", text=f"cannot open {args.port}")
        return 1
    taps: queue.Queue[np.ndarray] = queue.Queue()

    def write(frame: np.ndarray) -> None:
        write_frame(port, frame)

    network = NetworkConfig(connect=[args.connect], namespace=args.namespace)
    rest = np.zeros(12)
    started = time.monotonic()
    node = None
    while node is None:  # the launcher's router may not be up yet
        try:
            node = Node("sim_skin", network, announce=False)
        except NetworkError:
            if time.monotonic() - started > MAX_START_S:
                raise
            time.sleep(0.5)
    try:
        with node:
            node.subscriber("/sim_world/skin", SkinTap, Fifo(64), callback=lambda tap: taps.put(tap.taxels))
            say(event="ready")
            while time.monotonic() - started < MAX_LIFETIME_S:
                try:
                    taxels = taps.get(timeout=1.0 / REST_RATE_HZ)
                except queue.Empty:
                    write(rest)
                    continue
                # Back to back: writeStrict waits for each frame to be sent, and the reader keeps them all.
                for column in range(taxels.shape[1]):
                    write(taxels[:, column])
                for _ in range(10):
                    write(rest)
    except KeyboardInterrupt:
        pass
    finally:
        port.close()
        yarp.Network.fini()
    return 0


if __name__ == "__main__":
    sys.exit(main())
