"""A stand-in for the iCub skin: a real YARP ``BufferedPort<Vector>`` publishing frames at 50 Hz.

Run in the lab's namespace as ``python -m tests.yarp.skin_publisher --port NAME [--length N] [--raw]``.
It publishes rest frames (0, or 255 with ``--raw``) and, on a stdin line ``{"press": P, "frames": N,
"first": F, "count": C}``, N frames with pressure P on taxels F..F+C-1 (written as 255 - P with
``--raw``). It prints ``{"event": "ready"}`` once its port is registered and ``{"event": "pressed"}``
after each press has been written; ``{"quit": true}`` or end of input stops it.
"""

from __future__ import annotations

import argparse
import queue
import sys
import time
from typing import Any

import yarp

from tests.yarp.lines import commands_from_stdin, say

MAX_LIFETIME_S = 600.0


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--port", required=True)
    parser.add_argument("--length", type=int, default=192)
    parser.add_argument("--rate", type=float, default=50.0)
    parser.add_argument("--raw", action="store_true")
    args = parser.parse_args()
    yarp.Network.init()
    port = yarp.BufferedPortVector()
    if not port.open(args.port):
        say(event="error", text=f"cannot open {args.port}")
        return 1
    commands = commands_from_stdin()
    rest = 255.0 if args.raw else 0.0
    say(event="ready")
    press: dict[str, Any] | None = None
    left = 0
    period = 1.0 / args.rate
    next_at = time.monotonic()
    started = time.monotonic()
    try:
        while time.monotonic() - started < MAX_LIFETIME_S:
            if press is None:
                try:
                    command = commands.get_nowait()
                except queue.Empty:
                    command = None
                if command is not None:
                    if command.get("quit"):
                        break
                    press, left = command, int(command["frames"])
            vector = port.prepare()
            vector.resize(args.length, rest)
            for i in range(args.length):
                vector[i] = rest
            if press is not None:
                value = float(press["press"])
                first = int(press.get("first", 0))
                for i in range(first, first + int(press.get("count", 12))):
                    vector[i] = 255.0 - value if args.raw else value
                left -= 1
            port.writeStrict()
            if press is not None and left == 0:
                say(event="pressed", frames=int(press["frames"]))
                press = None
            next_at += period
            time.sleep(max(0.0, next_at - time.monotonic()))
    finally:
        port.close()
        yarp.Network.fini()
    return 0


if __name__ == "__main__":
    sys.exit(main())
