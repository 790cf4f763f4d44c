"""A module with a real YARP backend, driven over JSON lines (run in the lab's namespace).

``python -m tests.yarp.module_probe MODULE CONFIG_JSON`` builds the module from the config and runs it in a
:class:`MockRuntime` (its ports in memory, through the real codec; its backend talks to real YARP). It
prints ``{"event": "started"}`` (or ``{"event": "error", "text": ...}`` and exits 1), then one line
``{"event": "out", "attr": ATTR, ...fields}`` per message the module publishes. Input lines:
``{"deliver": PORT, "type": SCHEMA, "msg": {...}}`` delivers a message on a port; ``{"status": true}``
prints the module's status; ``{"quit": true}`` stops it.
"""

from __future__ import annotations

import contextlib
import json
import logging
import queue
import sys
import time

from tactile_mw.cli.common import import_message_packages
from tactile_mw.errors import TmwError
from tactile_mw.messages import encode, from_jsonable, message_type
from tactile_mw.module import build_module
from tactile_mw.ports import Publisher
from tactile_mw.testing import MockRuntime
from tests.yarp.lines import commands_from_stdin, say

MAX_LIFETIME_S = 600.0
TICK_S = 0.01


def main() -> int:
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(levelname)s %(name)s: %(message)s")
    import_message_packages()
    target, config = sys.argv[1], json.loads(sys.argv[2])
    try:
        runtime = MockRuntime(build_module(target, config))
    except TmwError as exc:
        say(event="error", text=str(exc))
        return 1
    commands = commands_from_stdin()
    say(event="started")
    outputs = [attr for attr, port in runtime.module.opened_ports.items() if isinstance(port, Publisher)]
    seen = dict.fromkeys(outputs, 0)
    started = time.monotonic()
    try:
        while time.monotonic() - started < MAX_LIFETIME_S:
            with contextlib.suppress(queue.Empty):
                command = commands.get(timeout=TICK_S)
                if command.get("quit"):
                    break
                if "deliver" in command:
                    msg = from_jsonable(message_type(command["type"]), command["msg"])
                    runtime.bus.deliver(command["deliver"], encode(msg, seq=1, stamp=time.time()))
                if command.get("status"):
                    runtime.bus.pump()
                    say(event="status", data=runtime.command("status").data)
            runtime.tick()
            for attr in outputs:
                published = runtime.outputs(attr)
                for msg in published[seen[attr] :]:
                    say(event="out", attr=attr, **msg.to_jsonable())
                seen[attr] = len(published)
    finally:
        runtime.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
