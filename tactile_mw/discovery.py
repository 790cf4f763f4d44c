"""Discovery with Zenoh liveliness tokens: who is alive, and with which ports.

Keys, under the namespace ``ns``:

- a node: ``ns/_alive/<node>``
- a port: ``ns/_alive/<node>/<direction>/<schema>/<port name without its leading slash>``, where
  ``direction`` is ``out``, ``in`` or ``rpc`` and ``schema`` is ``name~version`` (``req+rep`` for RPC).

A token disappears when its process ends, even after ``kill -9`` (at once on one host; after the lease,
10 s by default, across a network).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field

import zenoh

from tactile_mw.names import ALIVE


def _schema_chunk(schema_id: str) -> str:
    # ``name/version`` would split into two key chunks; keep it one.
    return schema_id.replace("/", "~")


def node_token_key(namespace: str, node: str) -> str:
    return f"{namespace}/{ALIVE}/{node}"


def port_token_key(namespace: str, node: str, direction: str, schema_id: str, port: str) -> str:
    return f"{namespace}/{ALIVE}/{node}/{direction}/{_schema_chunk(schema_id)}{port}"


@dataclass(frozen=True)
class PortInfo:
    node: str
    direction: str
    schema: str
    port: str


@dataclass
class NodeInfo:
    name: str
    ports: list[PortInfo] = field(default_factory=list)


def parse_token(namespace: str, key: str) -> tuple[str, PortInfo | None] | None:
    """(node, None) for a node token, (node, PortInfo) for a port token, None for anything else."""
    prefix = f"{namespace}/{ALIVE}/"
    if not key.startswith(prefix):
        return None
    parts = key[len(prefix) :].split("/")
    if len(parts) == 1:
        return parts[0], None
    if len(parts) < 4:
        return None
    node, direction, schema = parts[0], parts[1], parts[2].replace("~", "/")
    return node, PortInfo(node, direction, schema, "/" + "/".join(parts[3:]))


def list_alive(session: zenoh.Session, namespace: str, timeout: float = 2.0) -> dict[str, NodeInfo]:
    """Every node alive in ``namespace`` with its ports, by node name."""
    nodes: dict[str, NodeInfo] = {}
    ports: set[PortInfo] = set()
    for reply in session.liveliness().get(f"{namespace}/{ALIVE}/**", timeout=timeout):
        if reply.ok is None:
            continue
        parsed = parse_token(namespace, str(reply.ok.key_expr))
        if parsed is None:
            continue
        name, port = parsed
        if port is None:
            nodes.setdefault(name, NodeInfo(name))
        else:
            ports.add(port)
    for port in ports:
        # A port whose node token is gone (a race at exit) is still shown under its node.
        nodes.setdefault(port.node, NodeInfo(port.node)).ports.append(port)
    for info in nodes.values():
        info.ports.sort(key=lambda p: (p.direction, p.port))
    return nodes


class NodeWatcher:
    """Calls ``on_change(node, alive)`` as nodes appear and disappear; keeps the current set.

    The callback runs on Zenoh's thread: keep it short. ``wait_for`` blocks until a condition on the
    set of live nodes holds, with a timeout.
    """

    def __init__(
        self,
        session: zenoh.Session,
        namespace: str,
        on_change: Callable[[str, bool], None] | None = None,
    ) -> None:
        self.namespace = namespace
        self.alive: set[str] = set()
        self._on_change = on_change
        self._cond = threading.Condition()
        self._subscriber = session.liveliness().declare_subscriber(
            f"{namespace}/{ALIVE}/*", self._on_token, history=True
        )

    def _on_token(self, sample: zenoh.Sample) -> None:
        parsed = parse_token(self.namespace, str(sample.key_expr))
        if parsed is None or parsed[1] is not None:
            return
        node = parsed[0]
        alive = sample.kind == zenoh.SampleKind.PUT
        with self._cond:
            if alive:
                self.alive.add(node)
            else:
                self.alive.discard(node)
            self._cond.notify_all()
        if self._on_change is not None:
            self._on_change(node, alive)

    def poke(self) -> None:
        """Wake ``wait_for`` callers so they re-check a predicate that depends on something else too."""
        with self._cond:
            self._cond.notify_all()

    def wait_for(self, predicate: Callable[[set[str]], bool], timeout: float) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: predicate(self.alive), timeout=timeout)

    def close(self) -> None:
        self._subscriber.undeclare()
