"""The project's one exception hierarchy.

Every error raised on purpose by tactile-mw, its modules or the perception library derives from
:class:`TmwError`, so a caller can catch the project's errors without catching programming errors.
Messages say what went wrong *and* what to do next. This module imports nothing, so any layer may use it.
"""

from __future__ import annotations


class TmwError(Exception):
    """Base of every error the project raises on purpose."""


class ConfigError(TmwError, ValueError):
    """A configuration (file, ``--set`` override, network profile) is invalid; the message names the field."""


class RegistryError(ConfigError, LookupError):
    """An unknown entry was asked of a registry (module, backend, message type)."""


class MessageError(TmwError, ValueError):
    """A message does not match its schema (encode side: wrong type or field; decode side: bad bytes)."""


class DecodeError(MessageError):
    """A received sample could not be decoded; ``reason`` is a short, stable kind used for counting."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


class NetworkError(TmwError, ConnectionError):
    """The Zenoh session could not be opened or a peer/router could not be reached."""


class PortError(TmwError):
    """A port was misused: closed, wrong message type, bad name."""


class ReadTimeout(PortError, TimeoutError):
    """``read(timeout=...)`` found no message in time."""


class RpcError(TmwError):
    """Base of remote-procedure-call failures."""


class RpcNoServer(RpcError, LookupError):
    """Nobody serves this RPC port: the module is not running or the name is wrong."""


class RpcTimeout(RpcError, TimeoutError):
    """A server exists but did not answer in time."""


class RpcRemoteError(RpcError):
    """The server answered with an error."""


class ModuleError(TmwError):
    """A module failed to start, run or stop."""


class LaunchError(TmwError):
    """An application could not be launched, or one of its modules failed."""


class DataError(TmwError, ValueError):
    """A data file (dataset, recording, results) is missing, malformed or inconsistent; names the key."""


class ConformanceError(TmwError):
    """A module or backend breaks the contract :func:`tactile_mw.testing.check_module` and
    :func:`~tactile_mw.testing.check_backend` check; the message lists every problem found."""
