"""YARP-style port names and their Zenoh key expressions.

A port name is absolute and slash-separated, like YARP's: ``/perception/belief``. Under namespace ``tmw``
it becomes the key ``tmw/perception/belief``. Discovery tokens live under ``<namespace>/_alive/`` and RPC
ports are ordinary ports (``/<module>/rpc``) served by a queryable.
"""

from __future__ import annotations

import re

from tactile_mw.errors import ConfigError

_SEGMENT = re.compile(r"^[A-Za-z0-9_.\-]+$")
ALIVE = "_alive"


def check_port_name(name: str) -> str:
    """Return ``name`` if it is a valid port name, else raise with what is wrong."""
    if not name.startswith("/") or name == "/":
        raise ConfigError(f"port name {name!r} must start with '/' and have a segment, e.g. '/sensor/taps'")
    for segment in name[1:].split("/"):
        if not _SEGMENT.match(segment):
            raise ConfigError(
                f"port name {name!r}: segment {segment!r} may hold only letters, digits and '_', '.', '-'"
            )
    return name


def check_namespace(namespace: str) -> str:
    for segment in namespace.split("/"):
        if not _SEGMENT.match(segment):
            raise ConfigError(f"namespace {namespace!r}: use letters, digits and '_', '.', '-' only")
    return namespace


def check_module_name(name: str) -> str:
    if not _SEGMENT.match(name):
        raise ConfigError(f"module name {name!r}: use letters, digits and '_', '.', '-' only")
    return name


def port_key(namespace: str, port: str) -> str:
    return f"{namespace}{check_port_name(port)}"


def key_port(namespace: str, key: str) -> str:
    """Inverse of :func:`port_key`."""
    prefix = namespace + "/"
    if not key.startswith(prefix):
        raise ConfigError(f"key {key!r} is outside namespace {namespace!r}")
    return "/" + key[len(prefix) :]


def resolve_port(name: str, module: str) -> str:
    """The absolute name of a port declared as ``name`` in ``module``: relative names (``"taps"``) live
    under the module, ``/<module>/taps``."""
    absolute = name if name.startswith("/") else f"/{module}/{name}"
    return check_port_name(absolute)


def connection_port(address: str, where: str = "") -> str:
    """The port a connection address names: ``tactile_sensor/taps`` (or ``/tactile_sensor/taps``) ->
    ``/tactile_sensor/taps``. The first segment is the module that publishes or serves it."""
    port = address if address.startswith("/") else f"/{address}"
    if port.count("/") < 2:
        label = f"{where}: " if where else ""
        raise ConfigError(
            f"{label}{address!r} is not a connection: write MODULE/PORT, e.g. tactile_sensor/taps"
        )
    return check_port_name(port)


def port_module(port: str) -> str:
    """The module a port belongs to: its first segment (``/tactile_sensor/taps`` -> ``tactile_sensor``)."""
    return port.lstrip("/").split("/", 1)[0]
