"""The tactile sensor module with a real YARP backend, driven over JSON lines (run in the lab's namespace).

``python -m tests.yarp.sensor_probe CONFIG_JSON`` builds :class:`TactileSensor` from the config and runs it
in a :class:`MockRuntime` (its ports in memory, through the real codec; the backend talks to real YARP).
It prints ``{"event": "started"}`` (or ``{"event": "error", "text": ...}`` and exits 1), then one line per
tap and reflex the module publishes. Input lines: ``{"state": {MotorState fields}}`` delivers a motor state
on ``/motor_command/state``; ``{"status": true}`` prints the module's status; ``{"quit": true}`` stops.
"""

from __future__ import annotations

import contextlib
import json
import queue
import sys
import threading
import time
from typing import Any

from modules.messages import MotorState
from modules.tactile_sensor import TactileSensor
from tactile_mw.errors import TmwError
from tactile_mw.messages import encode
from tactile_mw.module import build_module
from tactile_mw.testing import MockRuntime

MAX_LIFETIME_S = 600.0
TICK_S = 0.01


def say(**event: Any) -> None:
    print(json.dumps(event), flush=True)


def main() -> int:
    import logging

    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(levelname)s %(name)s: %(message)s")
    config = json.loads(sys.argv[1])
    try:
        runtime = MockRuntime(build_module(TactileSensor, config))
    except TmwError as exc:
        say(event="error", text=str(exc))
        return 1
    commands: queue.Queue[dict[str, Any]] = queue.Queue()

    def read_stdin() -> None:
        for line in sys.stdin:
            commands.put(json.loads(line))
        commands.put({"quit": True})

    threading.Thread(target=read_stdin, daemon=True).start()
    say(event="started")
    seen = {"taps": 0, "reflex": 0}
    started = time.monotonic()
    try:
        while time.monotonic() - started < MAX_LIFETIME_S:
            with contextlib.suppress(queue.Empty):
                command = commands.get(timeout=TICK_S)
                if command.get("quit"):
                    break
                if "state" in command:
                    state = MotorState(**command["state"])
                    runtime.bus.deliver("/motor_command/state", encode(state, seq=1, stamp=time.time()))
                if command.get("status"):
                    runtime.bus.pump()
                    say(event="status", data=runtime.command("status").data)
            runtime.tick()
            for attr, kind in (("taps", "tap"), ("reflex", "reflex")):
                outputs = runtime.outputs(attr)
                for msg in outputs[seen[attr] :]:
                    fields = msg.model_dump(exclude={"taxels", "seq", "stamp"})
                    if attr == "taps":
                        fields["taxels"] = msg.taxels.tolist()
                    say(event=kind, **fields)
                seen[attr] = len(outputs)
    finally:
        runtime.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
