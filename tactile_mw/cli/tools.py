"""Inspection tools, like ``yarp name list``, ``yarp read``/``write``/``rpc`` and ``ros2 topic``."""

from __future__ import annotations

import contextlib
import itertools
import json
import queue
import statistics
import time
from collections import deque
from typing import Annotated, Any

import numpy as np
import typer
import zenoh

from tactile_mw.cli.common import import_message_packages, network_options, user_errors
from tactile_mw.discovery import list_alive
from tactile_mw.errors import (
    DecodeError,
    MessageError,
    NetworkError,
    PortError,
    RegistryError,
    RpcError,
    RpcNoServer,
)
from tactile_mw.messages import Frame, Message, bind, decode_frame, from_jsonable, message_type
from tactile_mw.module import Command, CommandReply, modules
from tactile_mw.names import check_port_name
from tactile_mw.network import NetworkConfig
from tactile_mw.node import Node

JsonFlag = Annotated[bool, typer.Option("--json", help="machine-readable JSON output")]
ToolTimeout = Annotated[float, typer.Option("--timeout", help="seconds to wait for an answer")]


def _tool_node(network: NetworkConfig) -> Node:
    return Node("_tmw_tool", network, announce=False)


@network_options
def list_command(
    as_json: JsonFlag = False,
    timeout: ToolTimeout = 2.0,
    *,
    network: NetworkConfig,
) -> None:
    """List the modules alive and their ports, with message types."""
    with user_errors(), _tool_node(network) as node:
        alive = list_alive(node.session, node.namespace, timeout=timeout)
    if as_json:
        typer.echo(
            json.dumps(
                {
                    name: [{"direction": p.direction, "port": p.port, "schema": p.schema} for p in info.ports]
                    for name, info in sorted(alive.items())
                },
                indent=2,
            )
        )
        return
    if not alive:
        typer.echo("no modules alive (is the application running, and on this namespace/router?)")
        return
    for name, info in sorted(alive.items()):
        typer.echo(name)
        for port in info.ports:
            typer.echo(f"  {port.direction:<4} {port.port:<40} {port.schema}")


def _port_schema(node: Node, port: str, timeout: float = 2.0) -> str | None:
    schemas = {
        p.schema
        for info in list_alive(node.session, node.namespace, timeout=timeout).values()
        for p in info.ports
        if p.port == port and p.direction in ("out", "in")
    }
    if len(schemas) > 1:
        raise PortError(f"{port} is declared with several types ({', '.join(sorted(schemas))}); pass --type")
    return next(iter(schemas), None)


def _resolve_type(node: Node, port: str, type_name: str | None) -> type[Message]:
    import_message_packages()
    if type_name is None:
        schema = _port_schema(node, port)
        if schema is None:
            raise PortError(f"no module declares {port}; pass --type SCHEMA (e.g. tmw.Tick)")
        type_name = schema.rsplit("/", 1)[0]
    return message_type(type_name.rsplit("/", 1)[0] if "/" in type_name else type_name)


def _frame_summary(frame: Frame, full_arrays: bool) -> str:
    parts = [f"[{frame.seq}] {frame.schema}/{frame.version}"]
    parts += [f"{k}={json.dumps(v)}" for k, v in frame.fields.items()]
    for name, arr in frame.arrays.items():
        if full_arrays:
            parts.append(f"{name}={json.dumps(arr.tolist())}")
        else:
            flat = arr.reshape(-1)
            head = np.array2string(flat[:6], separator=",", precision=4)
            more = "..." if flat.size > 6 else ""
            parts.append(f"{name}<{arr.dtype.name}{list(arr.shape)}>={head}{more}")
    return " ".join(parts)


def _frame_json(frame: Frame) -> str:
    return json.dumps(
        {
            "schema": frame.schema,
            "version": frame.version,
            "seq": frame.seq,
            "stamp": frame.stamp,
            **frame.fields,
            **{name: arr.tolist() for name, arr in frame.arrays.items()},
        }
    )


def _raw_subscription(node: Node, port: str) -> tuple[zenoh.Subscriber[None], queue.Queue[bytes]]:
    inbox: queue.Queue[bytes] = queue.Queue(maxsize=1000)

    def on_sample(sample: zenoh.Sample) -> None:
        # A terminal that cannot keep up loses samples here, never in the session.
        with contextlib.suppress(queue.Full):
            inbox.put_nowait(sample.payload.to_bytes())

    return node.session.declare_subscriber(node.key(check_port_name(port)), on_sample), inbox


@network_options
def echo_command(
    port: Annotated[str, typer.Argument(help="port name, e.g. /ticker/ticks")],
    count: Annotated[int, typer.Option("--count", "-n", help="stop after N samples (0: never)")] = 0,
    timeout: Annotated[
        float, typer.Option("--timeout", help="give up after S seconds without data (0: never)")
    ] = 0,
    as_json: JsonFlag = False,
    full: Annotated[bool, typer.Option("--full", help="print whole arrays")] = False,
    *,
    network: NetworkConfig,
) -> None:
    """Print the samples arriving on a port, decoded (any type: the wire format describes itself)."""
    import_message_packages()
    with user_errors(), _tool_node(network) as node:
        subscriber, inbox = _raw_subscription(node, port)
        shown = rejected = 0
        try:
            while count == 0 or shown < count:
                try:
                    payload = inbox.get(timeout=timeout if timeout > 0 else 1.0)
                except queue.Empty:
                    if timeout > 0:
                        typer.echo(f"error: no sample on {port} within {timeout:g} s", err=True)
                        raise typer.Exit(code=1) from None
                    continue
                try:
                    frame = decode_frame(payload)
                    _validate_if_known(frame)
                except DecodeError as exc:
                    rejected += 1
                    typer.echo(f"rejected sample on {port}: {exc}", err=True)
                    continue
                typer.echo(_frame_json(frame) if as_json else _frame_summary(frame, full))
                shown += 1
        except KeyboardInterrupt:
            pass
        finally:
            subscriber.undeclare()


def _validate_if_known(frame: Frame) -> None:
    try:
        cls = message_type(frame.schema)
    except MessageError:
        return
    bind(frame, cls)


@network_options
def hz_command(
    port: Annotated[str, typer.Argument(help="port name")],
    window: Annotated[int, typer.Option("--window", "-w", help="samples in the rate window")] = 100,
    duration: Annotated[float, typer.Option("--duration", help="stop after S seconds (0: never)")] = 0,
    *,
    network: NetworkConfig,
) -> None:
    """Print the rate at which samples arrive on a port, once a second."""
    with user_errors(), _tool_node(network) as node:
        arrivals: deque[float] = deque(maxlen=max(window, 2))
        started = time.monotonic()
        next_report = started + 1.0

        def on_sample(sample: zenoh.Sample) -> None:
            arrivals.append(time.monotonic())

        subscriber = node.session.declare_subscriber(node.key(check_port_name(port)), on_sample)
        try:
            end = started + duration if duration > 0 else float("inf")
            while time.monotonic() < end:
                time.sleep(max(0.0, min(next_report, end) - time.monotonic()))
                next_report += 1.0
                stamps = list(arrivals)
                if len(stamps) < 2:
                    typer.echo(f"{port}: no messages yet")
                    continue
                gaps = [b - a for a, b in itertools.pairwise(stamps)]
                mean = statistics.fmean(gaps)
                typer.echo(
                    f"{port}: {1.0 / mean:8.2f} Hz  min {min(gaps) * 1e3:.2f} ms"
                    f"  max {max(gaps) * 1e3:.2f} ms"
                    f"  std {statistics.pstdev(gaps) * 1e3:.2f} ms  window {len(stamps)}"
                )
        except KeyboardInterrupt:
            pass
        finally:
            subscriber.undeclare()


@network_options
def pub_command(
    port: Annotated[str, typer.Argument(help="port name")],
    data: Annotated[str, typer.Option("--json", help="the message's fields as JSON")] = "{}",
    type_name: Annotated[
        str | None, typer.Option("--type", help="message schema, if no module declares the port")
    ] = None,
    count: Annotated[int, typer.Option("--count", "-n", help="how many times to publish")] = 1,
    rate: Annotated[float, typer.Option("--rate", help="messages per second when count > 1")] = 10.0,
    wait: Annotated[float, typer.Option("--wait", help="seconds to wait for a subscriber first")] = 2.0,
    *,
    network: NetworkConfig,
) -> None:
    """Publish a message given as JSON on a port; the type comes from discovery or --type."""
    with user_errors(), _tool_node(network) as node:
        cls = _resolve_type(node, check_port_name(port), type_name)
        try:
            fields = json.loads(data)
        except json.JSONDecodeError as exc:
            raise MessageError(f"--json is not valid JSON: {exc}") from None
        if not isinstance(fields, dict):
            raise MessageError("--json must be a JSON object of the message's fields")
        msg = from_jsonable(cls, fields)
        publisher = node.publisher(port, cls)
        deadline = time.monotonic() + wait
        while not publisher.has_subscribers and time.monotonic() < deadline:
            time.sleep(0.02)
        if not publisher.has_subscribers:
            typer.echo(f"warning: nobody subscribes to {port}; publishing anyway", err=True)
        for i in range(count):
            publisher.publish(msg)
            if i + 1 < count:
                time.sleep(1.0 / rate)
        typer.echo(f"published {count} x {cls.schema_id()} on {port}")


@network_options
def rpc_command(
    module: Annotated[str, typer.Argument(help="module name, e.g. ticker")],
    command: Annotated[
        str, typer.Argument(help="help, status, describe, get, set, quit, or the module's own")
    ],
    args: Annotated[list[str] | None, typer.Argument(help="the command's arguments")] = None,
    as_json: JsonFlag = False,
    timeout: ToolTimeout = 5.0,
    *,
    network: NetworkConfig,
) -> None:
    """Send a command to a module's RPC port and print the answer."""
    with user_errors(), _tool_node(network) as node:
        reply = _call(node, module, command, args or [], timeout)
    if as_json:
        typer.echo(json.dumps(reply.model_dump(mode="json", exclude={"seq", "stamp"}), indent=2))
    elif reply.text:
        typer.echo(reply.text)
    elif reply.data is not None:
        typer.echo(json.dumps(reply.data, indent=2))
    if not reply.ok:
        if not as_json:
            typer.echo(f"error: {reply.text}", err=True)
        raise typer.Exit(code=1)


def _call(node: Node, module: str, command: str, args: list[str], timeout: float) -> CommandReply:
    client = node.rpc_client(f"/{module}/rpc", Command, CommandReply, timeout=timeout)
    try:
        return client.call(Command(command=command, args=args))
    except RpcNoServer:
        if module not in list_alive(node.session, node.namespace, timeout=min(timeout, 1.0)):
            raise
        # Alive but silent at once: the router dropped the request, which is what access control does.
        raise RpcNoServer(
            f"{module} is alive but nothing answered `{command}` on /{module}/rpc/{command}: the router's "
            "access control does not let this login send it (docs/operations.md, 'The security model'); "
            "send it from a login that may"
        ) from None


@network_options
def describe_command(
    module: Annotated[
        str, typer.Argument(help="a running module's name, or a module type (tmw run's names)")
    ],
    as_json: JsonFlag = False,
    timeout: ToolTimeout = 2.0,
    *,
    network: NetworkConfig,
) -> None:
    """Show a module's ports and parameters from their schemas (live if running, else from its type)."""
    with user_errors():
        info: dict[str, Any] | None = None
        try:
            with _tool_node(network) as node:
                info = _call(node, module, "describe", [], timeout).data
        except (RpcError, NetworkError):
            info = None  # not running (or no router): describe the type instead
        if info is None:
            try:
                info = modules.load(module).describe()
            except RegistryError as exc:
                raise RegistryError(
                    f"{module!r} is neither a running module nor a module type. {exc}"
                ) from None
    if as_json:
        typer.echo(json.dumps(info, indent=2))
        return
    typer.echo(f"{info['module']} (default name {info['default_name']}): {info['description']}")
    typer.echo("ports:")
    for port in info["ports"]:
        typer.echo(f"  {port['direction']:<4} {port.get('port', port['declared']):<36} {port['schema']}")
    typer.echo("parameters:")
    props = info["parameters"].get("properties", {})
    for name, prop in props.items():
        kind = prop.get("type") or " | ".join(p.get("type", "?") for p in prop.get("anyOf", []))
        required = name in info["parameters"].get("required", [])
        default = json.dumps(prop.get("default")) if "default" in prop else ("required" if required else "-")
        settable = " (settable)" if name in info.get("runtime_params", []) else ""
        typer.echo(f"  {name:<18} {kind:<18} {default:<12} {prop.get('description', '')}{settable}")
    if info.get("commands"):
        typer.echo("commands:")
        for name, text in info["commands"].items():
            typer.echo(f"  {name:<18} {text}")
