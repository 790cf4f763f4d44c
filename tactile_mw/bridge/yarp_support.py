"""What every YARP client of tactile-mw does the same way: import the bindings, find the name server,
open a port, each failure as one line that says what to do."""

from __future__ import annotations

import os
from typing import Any

from tactile_mw.errors import ModuleError

INSTALL_HINT = "make install-yarp (or pip install 'tactile-mw[yarp]', which builds YARP: about 10 minutes)"


def import_yarp(what: str) -> Any:
    """The ``yarp`` module; ``what`` (e.g. "the YARP bridge") names who needs it in the error.

    YARP's own log then shows its warnings and errors, not a line per port opened and connection made
    (set YARP_QUIET=0 to see those too): YARP reads the variable once, when it loads.
    """
    os.environ.setdefault("YARP_QUIET", "1")
    try:
        import yarp
    except ImportError:
        raise ModuleError(f"{what} needs YARP's Python bindings: {INSTALL_HINT}") from None
    return yarp


def name_server_answers(yarp: Any, timeout_s: float) -> bool:
    """Whether a name server is configured and answers. Without any configuration YARP's own
    ``checkNetwork`` says yes, and ports open "anonymous", reachable by nobody."""
    return bool(yarp.Network.getNameServerContact().isValid() and yarp.Network.checkNetwork(timeout_s))


def start_network(yarp: Any, timeout_s: float, what: str) -> None:
    """``Network.init``, then fail (after ``fini``) unless a name server answers within ``timeout_s``."""
    yarp.Network.init()
    if not name_server_answers(yarp, timeout_s):
        yarp.Network.fini()
        raise ModuleError(
            "no YARP name server answers (as `yarp conf` or YARP_NAMESPACE names it); start `yarpserver` "
            f"(or point `yarp conf` at the running one), then start {what} again"
        )


def open_port(port: Any, name: str, setting: str = "its port name") -> None:
    """Open (register) a YARP port under ``name``; ``setting`` is the config field to change on failure."""
    if not port.open(name):
        raise ModuleError(
            f"could not open the YARP port {name} (is the name in use? `yarp name list` shows it); "
            f"give {setting} another name"
        )


def close_port(port: Any) -> None:
    """Wake any reader blocked on the port, then unregister and close it."""
    port.interrupt()
    port.close()


def release(yarp: Any, port: Any) -> None:
    """Close ``port`` (if opened) and end the network ``start_network`` began (if it did)."""
    if port is not None:
        close_port(port)
    if yarp is not None:
        yarp.Network.fini()
