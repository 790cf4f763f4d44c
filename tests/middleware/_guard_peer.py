"""The other process of tests/middleware/test_port_guards.py: puts frames from a session of its own.

``python -m tests.middleware._guard_peer ROLE ENDPOINT NAMESPACE ARG...``, a client of the test's router:

- ``keys KEY...``: puts one valid ``tmw.Tick`` frame (count = its index) on each key expression, raw;
- ``publish PORT N``: publishes N ticks through a tactile-mw publisher, as a module does.

Each publisher first waits (bounded) for a matching subscriber. The peer then prints ``sent`` and stays
until its stdin closes, so that nothing it put is cut off by its exit.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from tactile_mw.examples import Tick
from tactile_mw.messages import encode
from tactile_mw.network import NetworkConfig, open_session
from tactile_mw.node import Node
from tactile_mw.ports import COMMAND, matching

MATCH_TIMEOUT_S = 20.0


def wait_matched(predicate: object, what: str) -> None:
    deadline = time.monotonic() + MATCH_TIMEOUT_S
    while not predicate():  # type: ignore[operator]
        if time.monotonic() > deadline:
            raise SystemExit(f"{what}: no subscriber matched within {MATCH_TIMEOUT_S} s")
        time.sleep(0.01)


def put_on_keys(network: NetworkConfig, keys: list[str]) -> None:
    session = open_session(network)
    try:
        for count, key in enumerate(keys):
            pub = session.declare_publisher(key, **COMMAND.publisher_options())
            wait_matched(lambda pub=pub: matching(pub.matching_status), key)
            pub.put(encode(Tick(count=count, values=np.zeros(1)), seq=count + 1, stamp=1.0, source=7))
        print("sent", flush=True)
        sys.stdin.readline()
    finally:
        session.close()


def publish(network: NetworkConfig, port: str, n: int) -> None:
    with Node("guard-peer", network) as node:
        pub = node.publisher(port, Tick, COMMAND)
        wait_matched(lambda: pub.has_subscribers, port)
        for count in range(n):
            pub.publish(Tick(count=count, values=np.zeros(1)))
        print("sent", flush=True)
        sys.stdin.readline()


def main(argv: list[str]) -> int:
    role, endpoint, namespace, *args = argv
    network = NetworkConfig(connect=[endpoint], namespace=namespace)
    if role == "keys":
        put_on_keys(network, args)
    elif role == "publish":
        publish(network, args[0], int(args[1]))
    else:
        raise SystemExit(f"unknown role {role!r}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
