"""What the inspection commands share: the raw traffic of a port, what to say when a port or a module does
not exist (from discovery, with the names it probably meant), and shell completion of port and module
names."""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import Annotated

import typer
import zenoh

from tactile_mw.cli.common import network_from
from tactile_mw.discovery import (
    NodeInfo,
    close_names,
    list_alive,
    list_all_alive,
    port_names,
    port_token_pattern,
    port_users,
)
from tactile_mw.errors import PortError, TmwError
from tactile_mw.names import check_port_name
from tactile_mw.network import NetworkConfig
from tactile_mw.node import Node

# How long a tool waits for a port that nobody publishes before it says so, unless --timeout is given.
PORT_WAIT_S = 5.0
# Completion runs while the user waits at the prompt: a short look, or nothing.
COMPLETION_TIMEOUT_S = 0.5
BUILT_IN_COMMANDS = ("help", "status", "describe", "get", "set", "quit")


def tool_node(network: NetworkConfig) -> Node:
    """A node that announces nothing: tools are not modules and do not show in ``tmw list``."""
    return Node("_tmw_tool", network, announce=False)


# -- what is missing, and what was probably meant -------------------------------------------------------
def alive_everywhere(node: Node, timeout: float = 1.0) -> dict[str, dict[str, NodeInfo]]:
    """Every namespace's live nodes, the node's own namespace read by a query of its own: an
    access-control list may allow a login to look into its namespace and not into every one."""
    everywhere = list_all_alive(node.session, timeout=timeout)
    own = list_alive(node.session, node.namespace, timeout=timeout)
    if own:
        everywhere[node.namespace] = own
    return everywhere


def missing_port_message(everywhere: dict[str, dict[str, NodeInfo]], namespace: str, port: str) -> str:
    """Why nothing arrives on ``port`` in ``namespace``, from what discovery saw in every namespace."""
    here = everywhere.get(namespace, {})
    users = port_users(here, port)
    if users.servers and not users.subscribers:
        module = users.servers[0]
        return f"{port} is the RPC port of {module}, not a stream: use `tmw rpc {module} help`"
    if users.subscribers:
        return (
            f"nobody publishes {port} (it is an input of {', '.join(users.subscribers)}): start the module "
            "that publishes it, or pass --timeout 0 to wait for it"
        )
    elsewhere = [
        ns for ns, alive in everywhere.items() if ns != namespace and port_users(alive, port).declared
    ]
    if elsewhere:
        return (
            f"no such port {port} in namespace {namespace}; it is in namespace {elsewhere[0]}: "
            f"pass --namespace {elsewhere[0]}"
        )
    close = close_names(port, port_names(here))
    if close:
        return f"no such port {port}; did you mean {' or '.join(close)}?"
    return (
        f"no such port {port} in namespace {namespace}: no module declares it and no sample came "
        "(`tmw list` shows the ports; --timeout 0 waits for it)"
    )


def missing_module_message(everywhere: dict[str, dict[str, NodeInfo]], namespace: str, module: str) -> str:
    """Why ``module`` does not answer in ``namespace``, when discovery does not see it there."""
    elsewhere = [ns for ns, alive in everywhere.items() if ns != namespace and module in alive]
    if elsewhere:
        return (
            f"no module {module} is alive in namespace {namespace}; it runs in namespace {elsewhere[0]}: "
            f"pass --namespace {elsewhere[0]}"
        )
    close = close_names(module, everywhere.get(namespace, {}))
    if close:
        return f"no module {module} is alive; did you mean {' or '.join(close)}?"
    return f"no module {module} is alive in namespace {namespace} (`tmw list` shows what is alive)"


def port_wait(timeout: float | None, duration: float = 0.0) -> float | None:
    """How long to wait for a port to be published: ``--timeout`` (0: forever) or :data:`PORT_WAIT_S`,
    never past ``--duration``. None means forever."""
    wait = PORT_WAIT_S if timeout is None else (timeout if timeout > 0 else None)
    if duration > 0:
        wait = duration if wait is None else min(wait, duration)
    return wait


# -- the raw traffic of a port --------------------------------------------------------------------------
@dataclass(frozen=True)
class Arrival:
    """One sample as it arrived: when (monotonic for intervals, wall clock for stamps), its size, its
    bytes (when kept)."""

    monotonic: float
    wall: float
    size: int
    payload: bytes | None


class PortTraffic:
    """The samples arriving on a port, undecoded, and whether anybody publishes it.

    A port is published once a sample came or a module declares it as an output (a liveliness token,
    seen at once when it appears). Zenoh's callbacks only time-stamp and queue; a consumer that cannot
    keep up loses samples here (counted in ``dropped``), never in the session.
    """

    def __init__(self, node: Node, port: str, *, payloads: bool, capacity: int = 1000) -> None:
        self.node = node
        self.port = check_port_name(port)
        self.dropped = 0
        self._payloads = payloads
        self._inbox: queue.Queue[Arrival] = queue.Queue(maxsize=capacity)
        self._published = threading.Event()
        session = node.session
        self._samples = session.declare_subscriber(node.key(self.port), self._on_sample)
        try:
            self._publishers = session.liveliness().declare_subscriber(
                port_token_pattern(node.namespace, "out", self.port), self._on_publisher, history=True
            )
        except BaseException:
            self._samples.undeclare()
            raise

    def _on_sample(self, sample: zenoh.Sample) -> None:
        arrival = Arrival(
            time.monotonic(),
            time.time(),
            len(sample.payload),
            sample.payload.to_bytes() if self._payloads else None,
        )
        try:
            self._inbox.put_nowait(arrival)
        except queue.Full:
            self.dropped += 1
        self._published.set()

    def _on_publisher(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self._published.set()

    def wait_published(self, timeout: float | None, until: Callable[[], bool] | None = None) -> None:
        """Return once the port is published, or once ``until()`` is true; after ``timeout`` s (None:
        never) raise :class:`PortError` saying what discovery sees instead (the port a typo meant, the
        namespace it lives in)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        # Short waits, so that Ctrl-C is taken at once.
        while not self._published.wait(0.2 if deadline is None else min(0.2, deadline - time.monotonic())):
            if until is not None and until():
                return
            if deadline is not None and time.monotonic() >= deadline:
                everywhere = alive_everywhere(self.node)
                raise PortError(missing_port_message(everywhere, self.node.namespace, self.port))

    def next(self, timeout: float) -> Arrival | None:
        """The next sample, waiting at most ``timeout`` s; None when none came."""
        try:
            return self._inbox.get(timeout=max(0.0, timeout))
        except queue.Empty:
            return None

    def close(self) -> None:
        self._publishers.undeclare()
        self._samples.undeclare()

    def __enter__(self) -> PortTraffic:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


# -- shell completion -----------------------------------------------------------------------------------
def _alive_for_completion(ctx: typer.Context) -> dict[str, NodeInfo]:
    """What is alive on the network the command line names so far; nothing if it cannot tell quickly."""
    params = ctx.params
    try:
        network = network_from(
            params.get("network_file"),
            params.get("mode"),
            params.get("connect"),
            params.get("listen"),
            params.get("namespace"),
        ).model_copy(update={"connect_timeout_s": COMPLETION_TIMEOUT_S})
        with tool_node(network) as node:
            return list_alive(node.session, node.namespace, timeout=COMPLETION_TIMEOUT_S)
    except TmwError:
        return {}


def complete_port(ctx: typer.Context, incomplete: str) -> list[tuple[str, str]]:
    alive = _alive_for_completion(ctx)
    return [
        (port, ", ".join(port_users(alive, port).schemas))
        for port in port_names(alive)
        if port.startswith(incomplete)
    ]


def complete_module(ctx: typer.Context, incomplete: str) -> list[str]:
    """Modules alive that serve commands."""
    return sorted(
        name
        for name, info in _alive_for_completion(ctx).items()
        if name.startswith(incomplete) and any(p.direction == "rpc" for p in info.ports)
    )


def complete_module_type(incomplete: str) -> list[str]:
    from tactile_mw.module import modules

    return [name for name in modules.names() if name.startswith(incomplete)]


def complete_module_or_type(ctx: typer.Context, incomplete: str) -> list[str]:
    return sorted(set(complete_module(ctx, incomplete)) | set(complete_module_type(incomplete)))


def complete_command(incomplete: str) -> list[str]:
    return [name for name in BUILT_IN_COMMANDS if name.startswith(incomplete)]


# -- arguments and options the inspection commands share ------------------------------------------------
JsonFlag = Annotated[bool, typer.Option("--json", help="machine-readable JSON output")]
PortArgument = Annotated[
    str, typer.Argument(help="port name, e.g. /ticker/ticks", autocompletion=complete_port)
]
PortTimeout = Annotated[
    float | None,
    typer.Option(
        "--timeout",
        help=f"seconds to wait for the port to be published before saying it does not exist "
        f"(default {PORT_WAIT_S:g}; 0: wait forever)",
    ),
]
