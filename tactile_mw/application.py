"""The application file's model: its modules, router and hosts, and what each module is started with.

Apart from the launcher that runs it, so that the connection check (:mod:`tactile_mw.wiring`) and the
launcher both read it without importing each other.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, field_validator

from tactile_mw.config import read_yaml
from tactile_mw.errors import ConfigError
from tactile_mw.names import check_module_name
from tactile_mw.network import DEFAULT_ROUTER, NetworkConfig, load_network

#: The host of a module or router that names none: the machine of the launch.
LOCAL = "local"
Policy = Literal["never", "on-failure"]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ModuleEntry(_Strict):
    module: str = Field(description="module type (tmw run's names) or package.module:Class")
    host: str = LOCAL
    config: dict[str, Any] = Field(default_factory=dict)
    config_file: Path | None = None
    restart: Policy = "never"
    max_restarts: int = Field(default=3, ge=0)
    ends_application: bool = Field(default=False, description="its clean exit stops the application")
    start_timeout_s: float = Field(default=30.0, gt=0)
    log_level: Literal["debug", "info", "warning", "error"] = Field(
        default="info", description="the module's log level (tmw run --log-level)"
    )
    inputs: dict[str, str | None] = Field(
        default_factory=dict, description="input -> MODULE/PORT it reads (null: unconnected)"
    )
    clients: dict[str, str | None] = Field(
        default_factory=dict, description="RPC client -> MODULE/SERVICE it calls (null: unconnected)"
    )


class RouterEntry(_Strict):
    host: str = LOCAL
    listen: list[str] = Field(default_factory=lambda: [DEFAULT_ROUTER])
    network: dict[str, Any] = Field(
        default_factory=dict, description="the router's own profile: TLS, passwords, access control"
    )
    restart: Policy = Field(
        default="on-failure", description="restart the router the launcher started when it exits"
    )
    max_restarts: int = Field(default=3, ge=0)


class HostEntry(_Strict):
    network: dict[str, Any] = Field(default_factory=dict, description="overrides of the application network")


class Application(_Strict):
    name: str
    description: str = ""
    params: dict[str, Any] = Field(default_factory=dict)
    network: dict[str, Any] = Field(default_factory=dict)
    router: RouterEntry | None = Field(default_factory=RouterEntry)
    hosts: dict[str, HostEntry] = Field(default_factory=lambda: {LOCAL: HostEntry()})
    modules: dict[str, ModuleEntry]
    external: list[str] = Field(
        default_factory=list,
        description="names of nodes outside the application (a bench, a bridge) whose ports it may read",
    )
    _unchecked: dict[str, str] = PrivateAttr(default_factory=dict)

    @property
    def unchecked(self) -> dict[str, str]:
        """Modules of other hosts whose config this machine cannot check, by name: what it lacks."""
        return self._unchecked

    @field_validator("modules")
    @classmethod
    def _names(cls, value: dict[str, ModuleEntry]) -> dict[str, ModuleEntry]:
        if not value:
            raise ValueError("an application needs at least one module")
        for name in value:
            check_module_name(name)
        return value

    def host_network(self, host: str) -> NetworkConfig:
        """The network a process on ``host`` uses: the application's, with the host's overrides."""
        if host not in self.hosts:
            raise ConfigError(f"host {host!r} is not in the application's hosts ({', '.join(self.hosts)})")
        data = dict(self.network)
        data.update(self.hosts[host].network)
        if "connect" not in data and self.router is not None:
            data["connect"] = self.router.listen
        return load_network(data)

    def launcher_network(self) -> NetworkConfig:
        """The network of a launcher that runs the whole application from a machine outside its hosts:
        the application's, dialling the router."""
        data = dict(self.network)
        if "connect" not in data and self.router is not None:
            data["connect"] = self.router.listen
        return load_network(data)

    def check_hosts(self) -> None:
        for name, entry in self.modules.items():
            if entry.host not in self.hosts:
                raise ConfigError(
                    f"modules.{name}.host: {entry.host!r} is not one of hosts ({', '.join(self.hosts)})"
                )
        if self.router is not None and self.router.host not in self.hosts:
            raise ConfigError(
                f"router.host: {self.router.host!r} is not one of hosts ({', '.join(self.hosts)})"
            )


def module_config(name: str, entry: ModuleEntry) -> dict[str, Any]:
    """What the module is started with: its ``config_file``, the entry's ``config`` over it, its name."""
    config: dict[str, Any] = read_yaml(entry.config_file) if entry.config_file else {}
    config.update(entry.config)
    config["name"] = name
    for section in ("inputs", "clients"):  # the application's connections, over any in the config
        given = getattr(entry, section)
        if given:
            config[section] = {**(config.get(section) or {}), **given}
    return config
