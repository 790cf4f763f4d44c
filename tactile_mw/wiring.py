"""The module graph of an application: who reads whom, from the application file or from discovery.

Each module entry of an application connects its inputs and RPC clients to the outputs and services of
the others (``inputs: {taps: tactile_sensor/taps}``, ``clients: {world: sim_world/robot}``); what it does
not name keeps the module's ``default_connections``. :func:`app_graph` resolves every connection and
checks it against the application: the module it names must be in the application, the port must be one
of that module's outputs (or services, or its ``rpc``), and the message type must be the one the input
reads. A mistake is a one-line :class:`ConfigError` naming the module, the input and the outputs it could
read (did-you-mean). :func:`live_graph` draws the same graph from the liveliness tokens of a running
namespace; :func:`graph_text` and :func:`draw_graph` show either.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from tactile_mw.application import Application, module_config
from tactile_mw.config import validate_model
from tactile_mw.discovery import NodeInfo
from tactile_mw.errors import ConfigError, RegistryError
from tactile_mw.module import Client, Command, Input, Module, modules
from tactile_mw.names import port_module

Kind = Literal["topic", "rpc"]


@dataclass(frozen=True)
class Link:
    """One connection: ``reader``'s input (or client) ``attr`` reads (or calls) ``port`` of ``writer``."""

    reader: str
    attr: str
    kind: Kind
    writer: str
    port: str
    schema: str
    default: bool = False  # from the module's default_connections, not the application file

    @property
    def address(self) -> str:
        return self.port.lstrip("/")


@dataclass
class Graph:
    name: str
    #: module name -> what it is (module type, and host in an application)
    modules: dict[str, str] = field(default_factory=dict)
    links: list[Link] = field(default_factory=list)
    #: (module, input or client) left unconnected (``null``)
    open: list[tuple[str, str]] = field(default_factory=list)
    #: outputs nobody reads: addresses ``module/port``
    unread: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class _Offer:
    kind: Kind
    schema: str


def offers(name: str, cls: type[Module[Any]]) -> dict[str, _Offer]:
    """What module ``name`` of class ``cls`` offers to be connected to, by port: outputs, services, rpc."""
    found = {f"/{name}/rpc": _Offer("rpc", Command.schema_id())}
    for decl in cls.port_declarations():
        if decl.direction == "out":
            found[f"/{name}/{decl.declared}"] = _Offer("topic", decl.msg_type.schema_id())
    for service in cls.service_declarations():
        found[f"/{name}/{service.attr}"] = _Offer("rpc", service.msg_type.schema_id())
    return found


def app_graph(app: Application) -> Graph:
    """Resolve and check every connection of ``app``; raises :class:`ConfigError` on the first bad one.

    Modules in ``app.unchecked`` (their type cannot be loaded on this machine) are left out of the check:
    their own inputs are not known, and a connection to them is taken as written."""
    classes: dict[str, type[Module[Any]]] = {}
    for name, entry in app.modules.items():
        if name in app.unchecked:
            continue
        try:
            classes[name] = modules.load(entry.module)
        except RegistryError as exc:
            raise ConfigError(f"modules.{name}.module: {exc}") from None
    offered = {port: offer for name, cls in classes.items() for port, offer in offers(name, cls).items()}
    graph = Graph(app.name, {n: f"{e.module} on {e.host}" for n, e in app.modules.items()})
    graph.modules.update({n: "outside the application" for n in app.external})
    for name, cls in classes.items():
        entry = app.modules[name]
        config = validate_model(cls.config_model, module_config(name, entry), where=f"modules.{name}.config")
        cls.check_connections(config, where=f"modules.{name}")
        for decl in cls.connection_declarations():
            section = "inputs" if isinstance(decl, Input) else "clients"
            where = f"modules.{name}.{section}.{decl.attr}"
            try:
                port = cls.connection_of(config, decl)
            except ConfigError:
                raise ConfigError(f"{where}: not connected; {_choices(offered, decl)}") from None
            if port is None:
                graph.open.append((name, decl.attr))
                continue
            default = decl.attr not in getattr(config, section)
            graph.links.append(_checked_link(name, decl, port, default, offered, app, where))
    read = {link.port for link in graph.links}
    graph.unread = sorted(p.lstrip("/") for p, o in offered.items() if o.kind == "topic" and p not in read)
    return graph


def _checked_link(
    name: str,
    decl: Input[Any] | Client[Any, Any],
    port: str,
    default: bool,
    offered: dict[str, _Offer],
    app: Application,
    where: str,
) -> Link:
    kind: Kind = "topic" if isinstance(decl, Input) else "rpc"
    writer = port_module(port)
    schema = decl.msg_type.schema_id()
    how = " (the module's default connection)" if default else ""
    address = port.lstrip("/")
    if writer in app.external:  # a node outside the application: its ports are not known here
        return Link(name, decl.attr, kind, writer, port, schema, default)
    if writer not in app.modules:
        raise ConfigError(
            f"{where}: {address}{how}: the application has no module {writer!r}; {_choices(offered, decl)}"
        )
    if writer in app.unchecked:
        return Link(name, decl.attr, kind, writer, port, schema, default)
    offer = offered.get(port)
    if offer is None or offer.kind != kind:
        what = "output" if kind == "topic" else "service"
        own = sorted(p.lstrip("/") for p, o in offered.items() if port_module(p) == writer and o.kind == kind)
        # The close match among the module's own ports, by their last part: ``ticker/tick`` -> ``ticks``.
        close = difflib.get_close_matches(address.split("/", 1)[1], [o.split("/", 1)[1] for o in own], n=1)
        hint = (
            f"; did you mean '{writer}/{close[0]}'?"
            if close
            else f" ({what}s of {writer}: {', '.join(own) or 'none'})"
        )
        raise ConfigError(f"{where}: {writer} has no {what} {address!r}{how}{hint}")
    if offer.schema != schema:
        raise ConfigError(
            f"{where}: {address} carries {offer.schema} but {decl.attr} reads {schema}; "
            f"{_choices(offered, decl)}"
        )
    return Link(name, decl.attr, kind, writer, port, schema, default)


def _choices(offered: dict[str, _Offer], decl: Input[Any] | Client[Any, Any]) -> str:
    """What to do: the ports of the application the input (or client) could be connected to."""
    kind = "topic" if isinstance(decl, Input) else "rpc"
    schema = decl.msg_type.schema_id()
    matching = sorted(p.lstrip("/") for p, o in offered.items() if o.kind == kind and o.schema == schema)
    if matching:
        return f"connect it to one of {', '.join(matching)} (or null to leave it unconnected)"
    what = "output" if kind == "topic" else "service"
    return f"no {what} of the application carries {schema}: set it to null to leave it unconnected"


def live_graph(alive: dict[str, NodeInfo], name: str = "live") -> Graph:
    """The graph of a running namespace from discovery: an input reads every output of the same port, and
    an RPC client calls every service of its port."""
    graph = Graph(name, {n: "" for n in alive})
    offered: dict[tuple[str, str], list[tuple[str, str]]] = {}
    for node in alive.values():
        for port in node.ports:
            if port.direction in ("out", "rpc"):
                offered.setdefault((port.direction, port.port), []).append((node.name, port.schema))
    read: set[str] = set()
    for node in alive.values():
        for port in node.ports:
            if port.direction not in ("in", "call"):
                continue
            kind: Kind = "topic" if port.direction == "in" else "rpc"
            sources = offered.get(("out" if kind == "topic" else "rpc", port.port), [])
            if not sources:
                graph.open.append((node.name, port.port.lstrip("/")))
            for writer, schema in sources:
                read.add(port.port)
                attr = port.port.rsplit("/", 1)[-1]
                graph.links.append(Link(node.name, attr, kind, writer, port.port, schema))
    writers = {port for direction, port in offered if direction == "out"}
    graph.unread = sorted(p.lstrip("/") for p in writers if p not in read)
    return graph


# -- showing a graph ----------------------------------------------------------------------------------
def _short(schema: str) -> str:
    return schema.split("/", 1)[0]  # without its version


def graph_text(graph: Graph) -> list[str]:
    """The graph as lines for a terminal: each connection from what is read to who reads it."""
    lines = [f"{graph.name}: {len(graph.modules)} modules, {len(graph.links)} connections"]
    for name, what in sorted(graph.modules.items()):
        lines.append(f"  {name}" + (f"  ({what})" if what else ""))
    width = max((len(link.address) for link in graph.links), default=0)
    lines.append("connections:")
    for link in sorted(graph.links, key=lambda link: (link.writer, link.port, link.reader)):
        arrow = f"--{_short(link.schema)}-->" if link.kind == "topic" else "<==rpc=="
        mark = "  (default)" if link.default else ""
        lines.append(f"  {link.address:<{width}} {arrow} {link.reader}.{link.attr}{mark}")
    if graph.open:
        lines.append("unconnected: " + ", ".join(f"{m}.{a}" for m, a in sorted(graph.open)))
    if graph.unread:
        lines.append("read by nobody: " + ", ".join(graph.unread))
    return lines


def draw_graph(graph: Graph, path: Path) -> Path:
    """Draw the graph into ``path`` (``.png`` or ``.svg``): modules on a circle, an arrow per connection
    labelled with its port (RPC calls dashed, from the caller to the service)."""
    suffix = path.suffix.lower()
    if suffix not in (".png", ".svg"):
        raise ConfigError(f"--out {path}: draw into a .png or .svg file")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import FancyArrowPatch

    names = sorted(graph.modules)
    count = max(len(names), 1)
    place = {
        n: (math.cos(2 * math.pi * i / count + math.pi / 2), math.sin(2 * math.pi * i / count + math.pi / 2))
        for i, n in enumerate(names)
    }
    fig, ax = plt.subplots(figsize=(10, 10))
    ax.set_xlim(-1.5, 1.5)
    ax.set_ylim(-1.5, 1.5)
    ax.set_aspect("equal")
    ax.axis("off")
    ax.set_title(f"{graph.name}: {len(graph.modules)} modules, {len(graph.links)} connections")
    pairs: dict[tuple[str, str, str], list[Link]] = {}
    for link in graph.links:
        source, target = (link.writer, link.reader) if link.kind == "topic" else (link.reader, link.writer)
        pairs.setdefault((source, target, link.kind), []).append(link)
    for (source, target, _), links in pairs.items():
        if source not in place or target not in place or source == target:
            continue
        rpc = links[0].kind == "rpc"
        arrow = FancyArrowPatch(
            place[source],
            place[target],
            arrowstyle="-|>",
            mutation_scale=18,
            connectionstyle="arc3,rad=0.15",
            linestyle="--" if rpc else "-",
            color="tab:gray" if rpc else "tab:blue",
            shrinkA=38,
            shrinkB=38,
        )
        ax.add_patch(arrow)
        (x0, y0), (x1, y1) = place[source], place[target]
        # The label sits off the middle, on the side the arc bends to.
        mx, my = (x0 + x1) / 2 + 0.08 * (y1 - y0), (y0 + y1) / 2 - 0.08 * (x1 - x0)
        label = "\n".join(sorted({link.port.rsplit("/", 1)[-1] for link in links}))
        ax.text(mx, my, label, fontsize=7, ha="center", va="center", color=arrow.get_edgecolor())
    for name, (x, y) in place.items():
        what = graph.modules[name]
        ax.text(
            x,
            y,
            f"{name}\n{what}" if what else name,
            ha="center",
            va="center",
            fontsize=9,
            bbox={"boxstyle": "round,pad=0.5", "facecolor": "white", "edgecolor": "black"},
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format=suffix[1:], bbox_inches="tight")
    plt.close(fig)
    return path
