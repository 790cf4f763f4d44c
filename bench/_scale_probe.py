"""Run inside a lab namespace by ``bench.scale``: every live module's ``status`` in the namespaces given.

``python -m bench._scale_probe PROFILE NAMESPACE...`` prints one JSON object, ``{namespace: {module:
status}}``, where each status is the module's ``tmw rpc NAME status`` data (its ports' counts among them).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from tactile_mw.cli.common import network_from
from tactile_mw.discovery import list_alive
from tactile_mw.errors import RpcError
from tactile_mw.module import Command, CommandReply
from tactile_mw.node import Node


def main(argv: list[str]) -> int:
    network = network_from(Path(argv[0]))
    found: dict[str, dict[str, object]] = {}
    for namespace in argv[1:]:
        with Node("_scale_probe", network.with_overrides(namespace=namespace), announce=False) as node:
            statuses: dict[str, object] = {}
            for module in sorted(list_alive(node.session, namespace, timeout=3.0)):
                client = node.rpc_client(f"/{module}/rpc", Command, CommandReply, timeout=10.0)
                try:
                    statuses[module] = client.call(Command(command="status")).data
                except RpcError as exc:
                    statuses[module] = {"error": str(exc)}
            found[namespace] = statuses
    print(json.dumps(found))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
