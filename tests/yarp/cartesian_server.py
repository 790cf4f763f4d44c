"""A small Cartesian controller on a real YARP RPC port, for the yarp robot backend's tests.

``python -m tests.yarp.cartesian_server --port /cartesian/rpc [--reach 100]`` serves the protocol of
``modules/motor_command/yarp_robot.py``: ``move x y z speed`` starts a straight motion at that speed (``ok``,
or ``fail out of reach`` past ``--reach`` mm on any axis), ``done`` answers ``yes``/``no``, ``where`` the
position, ``stop`` halts. The stage moves in simulated real time on a thread. It prints
``{"event": "ready"}``, then ``{"event": "request", "words": [...]}`` for each request; stdin end stops it.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from typing import Any

import yarp

from tests.yarp.lines import say

MAX_LIFETIME_S = 600.0
STEP_S = 0.005


class Stage:
    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.position = [0.0, 0.0, 5.0]  # at the tests' travel height
        self.target = list(self.position)
        self.speed = 1.0

    def run(self, stop: threading.Event) -> None:
        last = time.monotonic()
        while not stop.wait(STEP_S):
            now = time.monotonic()
            with self.lock:
                gap = [t - p for t, p in zip(self.target, self.position, strict=True)]
                distance = math.hypot(*gap)
                step = self.speed * (now - last)
                if distance <= step:
                    self.position = list(self.target)
                else:
                    self.position = [p + g * step / distance for p, g in zip(self.position, gap, strict=True)]
            last = now

    def answer(self, words: list[Any], reach: float) -> list[Any]:
        with self.lock:
            if words[:1] == ["move"] and len(words) == 5:
                x, y, z, speed = (float(w) for w in words[1:])
                if max(abs(x), abs(y), abs(z)) > reach:
                    return ["fail", "out", "of", "reach"]
                self.target, self.speed = [x, y, z], speed
                return ["ok"]
            if words == ["done"]:
                return ["yes" if self.position == self.target else "no"]
            if words == ["where"]:
                return list(self.position)
            if words == ["stop"]:
                self.target = list(self.position)
                return ["ok"]
            return ["fail", "unknown", "request"]


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--port", required=True)
    parser.add_argument("--reach", type=float, default=100.0)
    args = parser.parse_args()
    yarp.Network.init()
    port = yarp.RpcServer()
    if not port.open(args.port):
        say(event="error", text=f"cannot open {args.port}")
        return 1
    stage = Stage()
    stop = threading.Event()
    threading.Thread(target=stage.run, args=(stop,), daemon=True).start()

    def watch_stdin() -> None:
        sys.stdin.read()
        stop.set()

    def serve() -> None:
        while not stop.is_set():
            request = yarp.Bottle()
            if not port.read(request, True):
                continue
            words = [
                request.get(i).asString() if request.get(i).isString() else request.get(i).asFloat64()
                for i in range(request.size())
            ]
            say(event="request", words=words)
            reply = yarp.Bottle()
            for value in stage.answer(words, args.reach):
                if isinstance(value, str):
                    reply.addString(value)
                else:
                    reply.addFloat64(value)
            port.reply(reply)

    threading.Thread(target=watch_stdin, daemon=True).start()
    # Requests are served on a thread, so that the main one, waiting here, takes SIGINT at once.
    server = threading.Thread(target=serve, daemon=True)
    server.start()
    say(event="ready")
    try:
        stop.wait(MAX_LIFETIME_S)
    except KeyboardInterrupt:
        pass
    finally:
        stop.set()
        port.interrupt()
        server.join(timeout=5)
        port.close()
        yarp.Network.fini()
    return 0


if __name__ == "__main__":
    sys.exit(main())
