"""Discovery with Zenoh liveliness tokens: who is alive, and with which ports.

Keys, under the namespace ``ns``:

- a node: ``ns/_alive/<node>``
- a port: ``ns/_alive/<node>/<direction>/<schema>/<port name without its leading slash>``, where
  ``direction`` is ``out``, ``in``, ``rpc`` (a service) or ``call`` (an RPC client) and ``schema`` is
  ``name~version`` (``req+rep`` for RPC).

:func:`list_alive` reads one namespace; :func:`list_all_alive` reads every namespace at once (a
liveliness query on ``**/_alive/**``), which is how ``tmw list`` finds an application that set its own.

A token disappears when its process ends, even after ``kill -9`` (at once on one host; after the lease,
10 s by default, across a network).
"""

from __future__ import annotations

import difflib
import threading
from collections.abc import Callable, Iterable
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


def port_token_pattern(namespace: str, direction: str, port: str) -> str:
    """The key expression of every token that declares ``port`` in ``direction``, whatever node or type."""
    return f"{namespace}/{ALIVE}/*/{direction}/*{port}"


def _gather(tokens: Iterable[tuple[str, str]]) -> dict[str, NodeInfo]:
    """Nodes with their ports from (namespace, token key) pairs of one namespace."""
    nodes: dict[str, NodeInfo] = {}
    ports: set[PortInfo] = set()
    for namespace, key in tokens:
        parsed = parse_token(namespace, key)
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


def _token_keys(session: zenoh.Session, selector: str, timeout: float) -> list[str]:
    return [
        str(reply.ok.key_expr)
        for reply in session.liveliness().get(selector, timeout=timeout)
        if reply.ok is not None
    ]


def list_alive(session: zenoh.Session, namespace: str, timeout: float = 2.0) -> dict[str, NodeInfo]:
    """Every node alive in ``namespace`` with its ports, by node name."""
    return _gather((namespace, key) for key in _token_keys(session, f"{namespace}/{ALIVE}/**", timeout))


def token_namespace(key: str) -> str | None:
    """The namespace of a discovery token's key: the chunks before its first ``_alive`` chunk."""
    chunks = key.split("/")
    if ALIVE not in chunks[1:]:
        return None
    return "/".join(chunks[: chunks.index(ALIVE, 1)])


def list_all_alive(session: zenoh.Session, timeout: float = 2.0) -> dict[str, dict[str, NodeInfo]]:
    """Every node alive in every namespace: ``{namespace: {node name: NodeInfo}}``."""
    by_namespace: dict[str, list[str]] = {}
    for key in _token_keys(session, f"**/{ALIVE}/**", timeout):
        namespace = token_namespace(key)
        if namespace is not None:
            by_namespace.setdefault(namespace, []).append(key)
    return {
        namespace: _gather((namespace, key) for key in keys)
        for namespace, keys in sorted(by_namespace.items())
    }


@dataclass
class PortUsers:
    """Who declares one port: its message types and the nodes that publish, subscribe or serve it."""

    port: str
    schemas: list[str] = field(default_factory=list)
    publishers: list[str] = field(default_factory=list)
    subscribers: list[str] = field(default_factory=list)
    servers: list[str] = field(default_factory=list)

    @property
    def declared(self) -> bool:
        return bool(self.publishers or self.subscribers or self.servers)


def port_users(alive: dict[str, NodeInfo], port: str) -> PortUsers:
    users = PortUsers(port)
    by_direction = {"out": users.publishers, "in": users.subscribers, "rpc": users.servers}
    for name, info in sorted(alive.items()):
        for p in info.ports:
            if p.port == port and p.direction in by_direction:
                by_direction[p.direction].append(name)
                if p.schema not in users.schemas:
                    users.schemas.append(p.schema)
    users.schemas.sort()
    return users


def port_names(alive: dict[str, NodeInfo], directions: tuple[str, ...] = ("out", "in")) -> list[str]:
    """Every port declared by the nodes of ``alive`` in one of ``directions``, sorted."""
    return sorted({p.port for info in alive.values() for p in info.ports if p.direction in directions})


def close_names(name: str, candidates: Iterable[str]) -> list[str]:
    """The candidates that look like a misspelling of ``name``, closest first."""
    return difflib.get_close_matches(name, sorted(set(candidates)), n=3, cutoff=0.6)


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


class AliveTokens:
    """Every discovery token of ``namespace`` while it is open: the ones there when it starts (Zenoh's
    history) and any declared later, less the ones undeclared.

    A one-off query (:func:`list_alive`) sees what answered within its timeout; on a loaded machine a
    reply can miss it. A tool that watches for a while anyway (``tmw info``) keeps one of these open for
    the whole time and adds what it saw to the query's answer.
    """

    def __init__(self, session: zenoh.Session, namespace: str) -> None:
        self.namespace = namespace
        self._keys: set[str] = set()
        self._lock = threading.Lock()
        self._subscriber = session.liveliness().declare_subscriber(
            f"{namespace}/{ALIVE}/**", self._on_token, history=True
        )

    def _on_token(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._keys.add(key)
            else:
                self._keys.discard(key)

    def nodes(self) -> dict[str, NodeInfo]:
        """The nodes and ports alive now, as :func:`list_alive` gives them."""
        with self._lock:
            keys = sorted(self._keys)
        return _gather((self.namespace, key) for key in keys)

    def close(self) -> None:
        self._subscriber.undeclare()


def merge_alive(*views: dict[str, NodeInfo]) -> dict[str, NodeInfo]:
    """Nodes seen in any of ``views``, each with every port any of them saw."""
    merged: dict[str, NodeInfo] = {}
    for view in views:
        for name, info in view.items():
            into = merged.setdefault(name, NodeInfo(name))
            into.ports.extend(p for p in info.ports if p not in into.ports)
    for info in merged.values():
        info.ports.sort(key=lambda p: (p.direction, p.port))
    return merged
