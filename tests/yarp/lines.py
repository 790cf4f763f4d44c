"""The JSON-lines side of the lab's helper processes: events out on stdout, commands in from stdin."""

from __future__ import annotations

import json
import queue
import sys
import threading
from typing import Any


def say(**event: Any) -> None:
    print(json.dumps(event), flush=True)


def commands_from_stdin() -> queue.Queue[dict[str, Any]]:
    """Each stdin line, parsed, in a queue fed by a thread; the end of input queues ``{"quit": true}``."""
    commands: queue.Queue[dict[str, Any]] = queue.Queue()

    def read() -> None:
        for line in sys.stdin:
            commands.put(json.loads(line))
        commands.put({"quit": True})

    threading.Thread(target=read, name="stdin-commands", daemon=True).start()
    return commands
