"""The YARP bridge: YARP ports mirrored into tactile-mw ports and back, as a mapping declares.

For a ``to_yarp`` link the bridge subscribes to the tactile-mw port and writes each message, converted, on
a YARP port it opens (a ``BufferedPort<Bottle>`` or ``<Vector>``), so ``yarp read`` or any YARP module
sees it. For a ``from_yarp`` link it opens a YARP input port (others connect to it, e.g. ``yarp write``),
and publishes each Bottle or Vector it reads as a typed message. Links with ``connect`` are kept connected:
a YARP port that appears late, restarts, or loses its connection is reconnected within ``retry_s``, and so
are the bridge's own ports when the name server restarts. A YARP message that does not fit the mapping is
counted and logged once per link, and the bridge keeps running. It knows nothing of what the messages mean.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

from tactile_mw.bridge.mapping import BridgeMapping, Link
from tactile_mw.bridge.yarp_support import (
    close_port,
    import_yarp,
    name_server_answers,
    open_port,
    start_network,
)
from tactile_mw.errors import MessageError, ModuleError
from tactile_mw.messages import Message
from tactile_mw.network import NetworkConfig
from tactile_mw.node import Node
from tactile_mw.ports import Fifo

log = logging.getLogger("tactile_mw.bridge")
POLL_S = 0.005
INT32 = 2**31


def bottle_values(bottle: Any) -> list[Any]:
    """A Bottle's values as Python ints, floats, strings and lists."""
    values: list[Any] = []
    for i in range(bottle.size()):
        value = bottle.get(i)
        if value.isList():
            values.append(bottle_values(value.asList()))
        elif value.isString() or value.isVocab32():
            values.append(value.asString())
        elif value.isInt32() or value.isInt64() or value.isInt8() or value.isInt16():
            values.append(int(value.asInt64()))
        else:
            values.append(value.asFloat64())
    return values


def fill_bottle(bottle: Any, values: list[Any]) -> None:
    for value in values:
        if isinstance(value, list):
            fill_bottle(bottle.addList(), value)
        elif isinstance(value, str):
            bottle.addString(value)
        elif isinstance(value, bool | int) and -INT32 <= int(value) < INT32:
            bottle.addInt32(int(value))
        elif isinstance(value, int):
            bottle.addInt64(value)
        else:
            bottle.addFloat64(float(value))


class YarpLink:
    """One link's YARP port and counters."""

    def __init__(self, yarp: Any, link: Link) -> None:
        self.yarp = yarp
        self.link = link
        self.counts = {"messages": 0, "malformed": 0, "connects": 0}
        self.port: Any = None
        self.lock = threading.Lock()  # the port is written on a tactile-mw thread, reopened on the main one
        self._logged_malformed = False

    def open(self) -> None:
        link = self.link
        if link.direction == "from_yarp":
            port = self.yarp.BufferedPortBottle()
            port.setStrict(True)  # in order, nothing dropped: a command is not a sensor stream
        elif link.carrier == "vector":
            port = self.yarp.BufferedPortVector()
        else:
            port = self.yarp.BufferedPortBottle()
        open_port(port, link.yarp, f"the link's yarp port ({link.yarp})")
        self.port = port

    def malformed(self, problem: str) -> None:
        self.counts["malformed"] += 1
        if not self._logged_malformed:
            self._logged_malformed = True
            log.warning("bridge: dropped a message on %s (counted, logged once): %s", self.link.yarp, problem)

    @property
    def ends(self) -> tuple[str, str] | None:
        """The (source, destination) the bridge keeps connected, if the link names a peer."""
        link = self.link
        if link.connect is None:
            return None
        return (link.connect, link.yarp) if link.direction == "from_yarp" else (link.yarp, link.connect)

    def write(self, msg: Message) -> None:
        """To YARP: convert and write (on the tactile-mw port's own thread)."""
        values = self.link.to_values(msg)
        with self.lock:
            if self.port is None:
                return
            if self.link.carrier == "vector":
                vector = self.port.prepare()
                vector.resize(len(values), 0.0)
                for i, value in enumerate(values):
                    vector[i] = value
            else:
                bottle = self.port.prepare()
                bottle.clear()
                fill_bottle(bottle, values)
            self.port.write()
            self.counts["messages"] += 1

    def close(self) -> None:
        if self.port is not None:
            close_port(self.port)
            self.port = None


class YarpBridge:
    """Runs the links of a mapping until :meth:`stop`; ``run`` blocks."""

    def __init__(self, mapping: BridgeMapping, network: NetworkConfig) -> None:
        self.mapping = mapping
        self.network = network
        self._stop = threading.Event()
        self.links: list[YarpLink] = []
        self.connected: dict[str, bool] = {}
        self.name_server = True

    def stop(self) -> None:
        self._stop.set()

    def run(self, ready: Callable[[str], None] = log.info) -> None:
        yarp = import_yarp("the YARP bridge")
        start_network(yarp, self.mapping.name_server_timeout_s, "the bridge")
        try:
            with Node(self.mapping.name, self.network) as node:
                try:
                    self._open(yarp, node, ready)
                    ready(f"bridge {self.mapping.name} ready: {len(self.links)} links")
                    self._loop(yarp)
                finally:
                    for link in self.links:
                        link.close()
        finally:
            yarp.Network.fini()

    def _open(self, yarp: Any, node: Node, ready: Callable[[str], None]) -> None:
        readers: list[tuple[YarpLink, Any]] = []
        for link in self.mapping.links:
            yarp_link = YarpLink(yarp, link)
            yarp_link.open()
            self.links.append(yarp_link)
            if link.direction == "to_yarp":
                node.subscriber(link.tmw, link.msg_type, Fifo(256), callback=yarp_link.write)
                ready(f"  {link.tmw} ({link.type}) -> YARP {link.yarp} ({link.carrier})")
            else:
                readers.append((yarp_link, node.publisher(link.tmw, link.msg_type)))
                ready(f"  YARP {link.yarp} ({link.carrier}) -> {link.tmw} ({link.type})")
        self._readers = readers

    def _loop(self, yarp: Any) -> None:
        next_check = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_check:
                next_check = now + self.mapping.retry_s
                self._keep_connected(yarp)
            got = False
            for yarp_link, publisher in self._readers:
                while yarp_link.port is not None and (bottle := yarp_link.port.read(False)) is not None:
                    got = True
                    try:
                        msg = yarp_link.link.from_values(bottle_values(bottle))
                    except MessageError as exc:
                        yarp_link.malformed(str(exc))
                        continue
                    publisher.publish(msg)
                    yarp_link.counts["messages"] += 1
            if not got:
                self._stop.wait(POLL_S)

    def _keep_connected(self, yarp: Any) -> None:
        if not name_server_answers(yarp, 0.5):
            if self.name_server:
                log.warning(
                    "bridge: the YARP name server does not answer; retrying every %g s", self.mapping.retry_s
                )
            self.name_server = False
            return
        self.name_server = True
        for yarp_link in self.links:
            if not yarp.Network.queryName(yarp_link.link.yarp).isValid():
                # The name server restarted and forgot the bridge's port: register it again.
                log.warning("bridge: registering %s again (the name server forgot it)", yarp_link.link.yarp)
                with yarp_link.lock:
                    yarp_link.close()
                    try:
                        yarp_link.open()
                    except ModuleError as exc:
                        log.warning("bridge: %s", exc)
                        continue
            ends = yarp_link.ends
            if ends is None:
                continue
            source, destination = ends
            if yarp.Network.isConnected(source, destination, True):
                continue
            if self.connected.get(yarp_link.link.yarp):
                log.warning("bridge: %s -> %s is no longer connected; retrying", source, destination)
            self.connected[yarp_link.link.yarp] = False
            if yarp.Network.exists(yarp_link.link.connect, True) and yarp.Network.connect(
                source, destination, "", True
            ):
                yarp_link.counts["connects"] += 1
                self.connected[yarp_link.link.yarp] = True
                log.info("bridge: connected %s -> %s", source, destination)

    def status(self) -> dict[str, Any]:
        return {
            link.link.yarp: {**link.counts, "connected": self.connected.get(link.link.yarp)}
            for link in self.links
        }
