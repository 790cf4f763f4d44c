"""One config model for the Zenoh session, and opening sessions from it.

The single-machine default is a hub: every process is a *client* of a router on
``tcp/127.0.0.1:7447`` (``tmw launch`` starts one for you; ``tmw router`` runs one by hand). Multicast
scouting stays off: it is slow and unreliable in containers, and explicit endpoints make multi-machine
set-ups predictable. Peers are supported too; give them dialable listen endpoints and gossip.

Shared memory (``shared_memory``, on by default) is the local fast path for large messages: a put of at
least ``shared_memory_threshold_bytes`` towards a process on the same host whose session has shared memory
on too is written into a shared-memory buffer, and the receiver reads it there, instead of going through
the loopback socket. Towards anything else (another host, a session with it off) the same put goes over
the network, so nothing changes for publishers and subscribers: the switch only decides the way. Queries
and replies always take the network: under CPU load, shared-memory-promoted queries were seen dropped.
"""

from __future__ import annotations

import json
import socket
from pathlib import Path
from typing import Any, Literal

import zenoh as zn
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from tactile_mw.errors import ConfigError, NetworkError
from tactile_mw.large_messages import keep_large_buffers
from tactile_mw.names import check_namespace

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
#: Below this a message takes the network path even with shared memory on: a copy into the pool costs more
#: than a small frame's trip through the socket (zenoh's own default).
DEFAULT_SHM_THRESHOLD = 3072


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


def _existing_file(value: Path | None) -> Path | None:
    """A certificate, key or password file: an absolute path (``~`` expanded) to a file that exists.

    A relative path in a profile file or an application file is made absolute against that file's folder
    when it is read (:func:`with_files_from`); one that is still relative here came from nowhere in
    particular, and is refused rather than guessed against the working directory.
    """
    if value is None:
        return None
    path = value.expanduser()
    if not path.is_absolute():
        raise ValueError(
            f"{str(value)!r} is a relative path outside any profile file; give an absolute one "
            "(`tmw certs create DIR` prints them)"
        )
    if not path.is_file():
        raise ValueError(f"no file {path}; make test certificates and passwords with `tmw certs create`")
    return path


_FILE_FIELDS = {
    "tls": (
        "root_ca_certificate",
        "listen_certificate",
        "listen_private_key",
        "connect_certificate",
        "connect_private_key",
    ),
    "auth": ("password_file", "dictionary_file"),
}


def with_files_from(data: dict[str, Any], base_dir: Path) -> dict[str, Any]:
    """``data`` (a network profile, or part of one) with relative certificate, key and password paths made
    absolute against ``base_dir``, the folder of the file they were written in. Other values are kept."""
    out = dict(data)
    for section, names in _FILE_FIELDS.items():
        values = out.get(section)
        if not isinstance(values, dict):
            continue
        values = dict(values)
        for name in names:
            value = values.get(name)
            if isinstance(value, str | Path) and not Path(value).expanduser().is_absolute():
                values[name] = str((base_dir / value).resolve())
        out[section] = values
    return out


class TlsConfig(_Strict):
    """TLS for ``tls/host:port`` endpoints; absolute paths to PEM files."""

    root_ca_certificate: Path
    listen_certificate: Path | None = None
    listen_private_key: Path | None = None
    connect_certificate: Path | None = None
    connect_private_key: Path | None = None
    enable_mtls: bool = False
    verify_name_on_connect: bool = True

    check_files = field_validator(*_FILE_FIELDS["tls"])(_existing_file)


class UserPasswordConfig(_Strict):
    """User/password authentication: ``user``/``password`` to present, ``dictionary_file`` to check.

    ``password_file`` (a file holding the password, e.g. from ``tmw certs create``) keeps the secret out
    of the profile, so profiles can be shared and committed.
    """

    user: str | None = None
    password: str | None = None
    password_file: Path | None = None
    dictionary_file: Path | None = None

    check_files = field_validator(*_FILE_FIELDS["auth"])(_existing_file)

    @model_validator(mode="after")
    def _one_password(self) -> UserPasswordConfig:
        if self.password is not None and self.password_file is not None:
            raise ValueError("give password or password_file, not both")
        return self

    def zenoh_items(self) -> dict[str, str]:
        """The ``transport/auth/usrpwd`` settings, with ``password_file`` read."""
        items = {k: str(v) for k, v in self.model_dump(exclude_none=True).items() if k != "password_file"}
        if self.password_file is not None:
            try:
                items["password"] = self.password_file.read_text().strip()
            except OSError as exc:
                raise ConfigError(
                    f"network.auth.password_file: cannot read {self.password_file}: {exc.strerror}"
                ) from None
        return items


class NetworkConfig(_Strict):
    """How a process joins the system.

    ``zenoh`` holds raw overrides by config path (``{"transport/link/tx/lease": 3000}``) for anything not
    modelled here; an unknown path fails at load.
    """

    mode: Literal["client", "peer", "router"] = "client"
    connect: list[str] = Field(default_factory=lambda: [DEFAULT_ROUTER])
    listen: list[str] = Field(default_factory=list)
    namespace: str = "tmw"
    multicast_scouting: bool = False
    gossip: bool = False
    connect_timeout_s: float = Field(default=3.0, gt=0)
    shared_memory: bool = True
    shared_memory_threshold_bytes: int = Field(default=DEFAULT_SHM_THRESHOLD, ge=1)
    #: Keep freed buffers of up to 4 MB for reuse instead of returning them to the kernel at once (glibc;
    #: the whole process): a large frame's fresh buffer otherwise costs ~75 page faults. See
    #: tactile_mw.large_messages.
    keep_large_buffers: bool = True
    tls: TlsConfig | None = None
    auth: UserPasswordConfig | None = None
    access_control: dict[str, Any] | None = None
    zenoh: dict[str, Any] = Field(default_factory=dict)

    @field_validator("namespace")
    @classmethod
    def _namespace(cls, value: str) -> str:
        return check_namespace(value)

    @field_validator("connect", "listen")
    @classmethod
    def _endpoints(cls, value: list[str]) -> list[str]:
        for endpoint in value:
            proto, sep, rest = endpoint.partition("/")
            if not sep or not rest or proto not in {"tcp", "udp", "tls", "quic", "ws", "unixsock-stream"}:
                raise ValueError(
                    f"endpoint {endpoint!r} is not of the form 'tcp/HOST:PORT' (or tls/, udp/, quic/, ws/)"
                )
        return value

    def to_zenoh(self) -> zn.Config:
        """The equivalent ``zn.Config``; raises :class:`ConfigError` naming a key Zenoh refuses."""
        base: dict[str, Any] = {
            "mode": self.mode,
            "connect": {"endpoints": self.connect},
            "listen": {"endpoints": self.listen},
            "scouting": {
                "multicast": {"enabled": self.multicast_scouting},
                "gossip": {"enabled": self.gossip},
            },
        }
        base["transport"] = {"shared_memory": self._shared_memory()}
        if self.mode == "client":
            base["connect"]["timeout_ms"] = int(self.connect_timeout_s * 1000)
        if self.mode != "router":
            # Zenoh retries a lost link after 1 s, then 2, 4...: a router restarted in half a second would
            # be found only seconds later. Retry often and never wait more than a second between tries
            # (raw keys under `zenoh:`, e.g. connect/retry/period_max_ms, override this).
            base["connect"]["retry"] = {
                "period_init_ms": 100,
                "period_max_ms": 1000,
                "period_increase_factor": 1.5,
            }
        try:
            config = zn.Config.from_json5(json.dumps(base))
        except zn.ZError as exc:
            raise ConfigError(f"network: zenoh refused the config: {exc}") from None
        overrides: dict[str, Any] = {}
        if self.tls is not None:
            for key, value in self.tls.model_dump(exclude_none=True).items():
                overrides[f"transport/link/tls/{key}"] = str(value) if isinstance(value, Path) else value
        if self.auth is not None:
            for key, value in self.auth.zenoh_items().items():
                overrides[f"transport/auth/usrpwd/{key}"] = value
        if self.access_control is not None:
            overrides["access_control"] = self.access_control
        overrides.update(self.zenoh)
        for path, value in overrides.items():
            try:
                config.insert_json5(path, json.dumps(value))
            except zn.ZError as exc:
                raise ConfigError(
                    f"network: zenoh key {path!r} refused ({exc}); check its spelling"
                ) from None
        return config

    def _shared_memory(self) -> dict[str, Any]:
        if not self.shared_memory:
            return {"enabled": False}
        return {
            "enabled": True,
            "transport_optimization": {
                "enabled": True,
                "message_size_threshold": self.shared_memory_threshold_bytes,
                "messages": ["put"],
            },
        }

    def with_overrides(
        self,
        *,
        mode: str | None = None,
        connect: list[str] | None = None,
        listen: list[str] | None = None,
        namespace: str | None = None,
    ) -> NetworkConfig:
        """A copy with command-line flags applied (the zenoh examples' shared flag set)."""
        data = self.model_dump()
        if mode is not None:
            data["mode"] = mode
        if connect:
            data["connect"] = connect
        if listen:
            data["listen"] = listen
        if namespace is not None:
            data["namespace"] = namespace
        return load_network(data)


def load_network(data: dict[str, Any] | None = None) -> NetworkConfig:
    from tactile_mw.config import validate_model

    return validate_model(NetworkConfig, data or {}, where="network")


def open_session(network: NetworkConfig) -> zn.Session:
    """Open a session, turning Zenoh's connection failures into an error that says what to do."""
    config = network.to_zenoh()
    if network.keep_large_buffers:
        keep_large_buffers()
    try:
        return zn.open(config)
    except zn.ZError as exc:
        text = str(exc).split(" at /")[0]
        # A client fails only to connect; probing tells a router that refused it from no router at all.
        listening = [e for e in network.connect if _listening(e)] if network.mode == "client" else []
        if listening:
            raise NetworkError(
                f"{', '.join(listening)} is up but did not accept this session ({text}): check the "
                "profile's auth (user and password), its TLS certificates (the CA, and this host's own "
                "when the router asks for one) and the endpoint's protocol (tcp/ or tls/)"
            ) from None
        if network.mode == "client":
            raise NetworkError(
                f"could not reach a router at {', '.join(network.connect)} ({text}). "
                "Start one with `tmw router`, or launch the application with `tmw launch`, "
                "or point --connect at a running router."
            ) from None
        raise NetworkError(f"could not open a {network.mode} session: {text}") from None


def _listening(endpoint: str, timeout: float = 0.3) -> bool:
    """Whether a TCP listener answers at a ``tcp/`` or ``tls/`` endpoint (to tell refusal from absence)."""
    proto, _, address = endpoint.partition("/")
    host, _, port = address.split("?")[0].split("#")[0].rpartition(":")
    if proto not in ("tcp", "tls") or not port.isdigit():
        return False
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout):
            return True
    except OSError:
        return False
