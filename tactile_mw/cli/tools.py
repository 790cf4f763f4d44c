"""Inspection tools, like ``yarp name list``, ``yarp read``/``write``/``rpc`` and ``ros2 topic``.

Rates, bandwidth, delays and ``tmw info`` are in :mod:`tactile_mw.cli.measure`; what they share with these
(a port's raw traffic, the did-you-mean of a missing port or module, completion) in
:mod:`tactile_mw.cli.introspection`.
"""

from __future__ import annotations

import json
import time
from typing import Annotated, Any

import numpy as np
import typer

from tactile_mw.cli.common import import_message_packages, network_options, user_errors
from tactile_mw.cli.introspection import (
    JsonFlag,
    PortArgument,
    PortTimeout,
    PortTraffic,
    alive_everywhere,
    complete_command,
    complete_module,
    complete_module_or_type,
    missing_module_message,
    missing_port_message,
    port_wait,
    tool_node,
)
from tactile_mw.discovery import NodeInfo, list_alive, list_all_alive
from tactile_mw.errors import (
    DecodeError,
    MessageError,
    NetworkError,
    PortError,
    RegistryError,
    RpcError,
    RpcNoServer,
    TmwError,
)
from tactile_mw.executors import DAEMON_NAMESPACE
from tactile_mw.launcher import running_launches
from tactile_mw.messages import Frame, Message, bind, decode_frame, from_jsonable, message_type
from tactile_mw.module import Command, CommandReply, modules
from tactile_mw.names import check_port_name
from tactile_mw.network import NetworkConfig
from tactile_mw.node import Node

ToolTimeout = Annotated[float, typer.Option("--timeout", help="seconds to wait for an answer")]
ModuleArgument = Annotated[
    str, typer.Argument(help="module name, e.g. ticker", autocompletion=complete_module)
]


def _ports_json(info: NodeInfo) -> list[dict[str, str]]:
    return [{"direction": p.direction, "port": p.port, "schema": p.schema} for p in info.ports]


def _print_modules(alive: dict[str, NodeInfo], namespace: str | None = None) -> None:
    for name, info in sorted(alive.items()):
        typer.echo(name if namespace is None else f"{name}  (namespace {namespace})")
        for port in info.ports:
            typer.echo(f"  {port.direction:<4} {port.port:<40} {port.schema}")


def launches_alive(network: NetworkConfig, timeout: float) -> list[dict[str, Any]]:
    """Every launch running: this machine's (each on its own router), and those announced on the tool's
    router by launchers elsewhere (``launch_<id>`` in namespace ``_tmw``); each with its live modules."""
    launches = running_launches()
    known = {launch["id"] for launch in launches}
    try:
        with tool_node(network) as node:
            everywhere = list_all_alive(node.session, timeout=timeout)
    except NetworkError:
        if not launches:
            raise
        everywhere = {}  # no router at the tool's endpoint: this machine's launches, on their own
    for name in everywhere.get(DAEMON_NAMESPACE, {}):
        launch_id = name.removeprefix("launch_")
        if name.startswith("launch_") and launch_id not in known:
            found = [ns for ns in everywhere if ns.endswith(f"-{launch_id}")]
            launches.append({"id": launch_id, "namespace": found[0] if found else None})
    for launch in launches:
        namespace = launch.get("namespace")
        if not namespace:
            launch["modules"] = []
            continue
        if namespace in everywhere and launch.get("connect") in (None, network.connect):
            launch["modules"] = sorted(everywhere[namespace])
            continue
        try:
            reach = network.with_overrides(connect=launch["connect"], namespace=namespace)
            with tool_node(reach) as node:
                launch["modules"] = sorted(list_alive(node.session, namespace, timeout=timeout))
        except TmwError as exc:
            launch["modules"] = []
            launch["error"] = str(exc)
    return launches


def _print_launches(launches: list[dict[str, Any]]) -> None:
    for launch in launches:
        what = launch.get("application", "?")
        where = f", router {', '.join(launch['router'])}" if launch.get("router") else ""
        pid = f", pid {launch['pid']}" if "pid" in launch else ""
        typer.echo(f"launch {launch['id']}: {what}, namespace {launch.get('namespace')}{where}{pid}")
        typer.echo(f"  modules: {', '.join(launch['modules']) or '-'}")


def _list_launches(network: NetworkConfig, timeout: float, as_json: bool) -> None:
    with user_errors():
        found = launches_alive(network, timeout)
    if as_json:
        typer.echo(json.dumps(found, indent=2))
    elif not found:
        typer.echo("no launches running (on this machine, or announced on this router)")
    else:
        _print_launches(found)


@network_options
def list_command(
    as_json: JsonFlag = False,
    timeout: ToolTimeout = 2.0,
    launches: Annotated[
        bool,
        typer.Option(
            "--launches", help="list the launches running (this machine's and those on this router)"
        ),
    ] = False,
    *,
    network: NetworkConfig,
    namespace_given: bool,
) -> None:
    """List the modules alive and their ports, with message types: in every namespace, or in --namespace.

    With --json: {module: [ports]} for one namespace, {namespace: {module: [ports]}} for every namespace.
    With --launches: every launch running, each with its id, application, namespace, router and modules.
    """
    if launches:
        _list_launches(network, timeout, as_json)
        return
    if namespace_given:
        with user_errors(), tool_node(network) as node:
            alive = list_alive(node.session, node.namespace, timeout=timeout)
            # Only when there is nothing to show: a login may see its namespace and not all of them.
            elsewhere = [] if alive or as_json else list(list_all_alive(node.session, timeout=timeout))
        if as_json:
            typer.echo(json.dumps({name: _ports_json(info) for name, info in alive.items()}, indent=2))
            return
        if not alive:
            typer.echo("no modules alive (is the application running, and on this namespace/router?)")
            if elsewhere:
                typer.echo(
                    f"modules are alive in namespace {', '.join(elsewhere)}: `tmw list` without "
                    "--namespace shows them"
                )
            return
        _print_modules(alive)
        return
    with user_errors(), tool_node(network) as node:
        everywhere = list_all_alive(node.session, timeout=timeout)
    if as_json:
        typer.echo(
            json.dumps(
                {
                    ns: {name: _ports_json(info) for name, info in alive.items()}
                    for ns, alive in everywhere.items()
                },
                indent=2,
            )
        )
        return
    if not everywhere:
        typer.echo("no modules alive in any namespace (is the application running, and on this router?)")
        others = [launch for launch in running_launches() if launch.get("connect") != network.connect]
        if others:
            typer.echo(f"{len(others)} launch(es) run on other routers: `tmw list --launches` shows them")
        return
    for ns, alive in everywhere.items():
        _print_modules(alive, ns)
    if any(ns != network.namespace for ns in everywhere):
        typer.echo(
            f"(other commands look in namespace {network.namespace} unless given --namespace NAME "
            "or TMW_NAMESPACE=NAME)"
        )


def _port_schema(alive: dict[str, NodeInfo], port: str) -> str | None:
    schemas = {
        p.schema
        for info in alive.values()
        for p in info.ports
        if p.port == port and p.direction in ("out", "in")
    }
    if len(schemas) > 1:
        raise PortError(f"{port} is declared with several types ({', '.join(sorted(schemas))}); pass --type")
    return next(iter(schemas), None)


def _resolve_type(node: Node, port: str, type_name: str | None) -> type[Message]:
    import_message_packages()
    if type_name is None:
        everywhere = alive_everywhere(node, timeout=2.0)
        schema = _port_schema(everywhere.get(node.namespace, {}), port)
        if schema is None:
            raise PortError(
                f"{missing_port_message(everywhere, node.namespace, port)} To publish on it anyway, "
                "pass --type SCHEMA (e.g. tmw.Tick)"
            )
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


@network_options
def echo_command(
    port: PortArgument,
    count: Annotated[int, typer.Option("--count", "-n", help="stop after N samples (0: never)")] = 0,
    timeout: PortTimeout = None,
    as_json: JsonFlag = False,
    full: Annotated[bool, typer.Option("--full", help="print whole arrays")] = False,
    *,
    network: NetworkConfig,
) -> None:
    """Print the samples arriving on a port, decoded (any type: the wire format describes itself).

    A port nobody publishes is reported after --timeout (with the port it probably meant); an explicit
    --timeout also ends the echo after that many seconds without a sample.
    """
    import_message_packages()
    with user_errors(), tool_node(network) as node, PortTraffic(node, port, payloads=True) as traffic:
        shown = 0
        try:
            traffic.wait_published(port_wait(timeout))
            while count == 0 or shown < count:
                arrival = traffic.next(timeout if timeout else 1.0)
                if arrival is None:
                    if timeout:
                        raise PortError(f"no sample on {port} within {timeout:g} s")
                    continue
                try:
                    frame = decode_frame(arrival.payload or b"")
                    _validate_if_known(frame)
                except DecodeError as exc:
                    typer.echo(f"rejected sample on {port}: {exc}", err=True)
                    continue
                typer.echo(_frame_json(frame) if as_json else _frame_summary(frame, full))
                shown += 1
        except KeyboardInterrupt:
            pass


def _validate_if_known(frame: Frame) -> None:
    try:
        cls = message_type(frame.schema)
    except MessageError:
        return
    bind(frame, cls)


@network_options
def pub_command(
    port: PortArgument,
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
    with user_errors(), tool_node(network) as node:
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
    module: ModuleArgument,
    command: Annotated[
        str,
        typer.Argument(
            help="help, status, describe, get, set, quit, or the module's own",
            autocompletion=complete_command,
        ),
    ],
    args: Annotated[list[str] | None, typer.Argument(help="the command's arguments")] = None,
    as_json: JsonFlag = False,
    timeout: ToolTimeout = 5.0,
    *,
    network: NetworkConfig,
) -> None:
    """Send a command to a module's RPC port and print the answer (a refusal once, on stderr)."""
    with user_errors(), tool_node(network) as node:
        reply = _call(node, module, command, args or [], timeout)
    if as_json:
        typer.echo(json.dumps(reply.model_dump(mode="json", exclude={"seq", "stamp"}), indent=2))
    elif not reply.ok:
        typer.echo(f"error: {reply.text}", err=True)
    elif reply.text:
        typer.echo(reply.text)
    elif reply.data is not None:
        typer.echo(json.dumps(reply.data, indent=2))
    if not reply.ok:
        raise typer.Exit(code=1)


def _call(node: Node, module: str, command: str, args: list[str], timeout: float) -> CommandReply:
    client = node.rpc_client(f"/{module}/rpc", Command, CommandReply, timeout=timeout)
    try:
        return client.call(Command(command=command, args=args))
    except RpcNoServer:
        everywhere = alive_everywhere(node, timeout=min(timeout, 1.0))
        alive = everywhere.get(node.namespace, {})
        if module not in alive:
            raise RpcNoServer(missing_module_message(everywhere, node.namespace, module)) from None
        if not any(p.direction == "rpc" for p in alive[module].ports):
            raise RpcNoServer(
                f"{module} is alive but serves no commands (it is a plain node, not a module); "
                "`tmw list` shows the modules and their rpc ports"
            ) from None
        # Alive but silent at once: the router dropped the request, which is what access control does.
        raise RpcNoServer(
            f"{module} is alive but nothing answered `{command}` on /{module}/rpc/{command}: the router's "
            "access control does not let this login send it (docs/operations.md, 'The security model'); "
            "send it from a login that may"
        ) from None


@network_options
def describe_command(
    module: Annotated[
        str,
        typer.Argument(
            help="a running module's name, or a module type (`tmw modules` lists them)",
            autocompletion=complete_module_or_type,
        ),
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
            with tool_node(network) as node:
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
        # A running module says what each input reads; a module type, its default connection.
        shown = port.get("port", port["declared"]) if port["direction"] == "out" else port["attr"]
        reads = port.get("port", port.get("default")) if port["direction"] == "in" else None
        where = (
            f"  <- {str(reads).lstrip('/') if reads else 'unconnected'}" if port["direction"] == "in" else ""
        )
        typer.echo(f"  {port['direction']:<4} {shown:<36} {port['schema']}{where}")
    for client in info.get("clients", []):
        target = client.get("default")
        typer.echo(f"  rpc  {client['attr']:<36} {client['schema']}  calls {target or 'unconnected'}")
    for service in info.get("services", []):
        typer.echo(f"  serv {service['attr']:<36} {service['schema']}")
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


def modules_command(as_json: JsonFlag = False) -> None:
    """List the module types `tmw run` and application files can start (built in and from packages)."""
    rows = []
    for name in modules.names():
        try:
            info = modules.load(name).describe()
        except RegistryError as exc:
            rows.append({"name": name, "available": False, "description": str(exc)})
            continue
        summary = info["description"].strip().splitlines()[0] if info["description"].strip() else ""
        rows.append({"name": name, "available": True, "class": info["module"], "description": summary})
    if as_json:
        typer.echo(json.dumps(rows, indent=2))
        return
    for row in rows:
        state = "" if row["available"] else "unavailable: "
        typer.echo(f"{row['name']:<20} {state}{row['description']}")
    typer.echo("(`tmw describe NAME` shows a type's ports and parameters; `tmw run NAME` starts one)")
