"""Swappable implementations behind a module, chosen in config as ``backend: {id: NAME, params: {...}}``.

A backend is a class with a pydantic ``Params`` model (``extra="forbid"``), opened with the module's node
and closed when the module stops. Each kind of backend (a sensor, a robot...) has a
:class:`BackendRegistry`: a base class every implementation derives from, and an entry-point group through
which another package adds its own, with one line of its ``pyproject.toml``::

    [project.entry-points."tactile_mw.sensor_backends"]
    lab_skin = "lab_pkg.skin:LabSkin"

after which ``backend: {id: lab_skin}`` selects it. An unknown name fails at config load with the known
names; a backend whose SDK is missing fails with the install line its registration gives.
:func:`tactile_mw.testing.check_backend` checks an implementation against its kind's contract.
"""

from __future__ import annotations

from typing import Any, ClassVar, Generic, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from tactile_mw.config import format_validation_error
from tactile_mw.errors import ConfigError
from tactile_mw.node import NodeProtocol
from tactile_mw.registry import Registry
from tactile_mw.rpc import Executor


class BackendParams(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Backend:
    """What every backend has: validated params, ``open`` with the module's node, ``close``."""

    Params: ClassVar[type[BackendParams]] = BackendParams

    def __init__(self, params: BackendParams) -> None:
        self.params = params

    def open(self, node: NodeProtocol, call_soon: Executor) -> None:
        """Connect to the hardware. ``call_soon`` runs a function on the module's thread. Ports made on
        ``node`` close with it; threads, devices and files the backend opens are for ``close`` to end."""

    def close(self) -> None:
        """Release the hardware; called once, also after errors."""

    def status(self) -> dict[str, Any]:
        """What the module's ``status`` reports of the hardware (connection, counts); empty if nothing."""
        return {}


B = TypeVar("B", bound=Backend)


class BackendRegistry(Registry[B], Generic[B]):
    """The backends of one kind: each derives from ``base``; more come from the entry points of ``group``.

    ``base`` may be abstract: what an implementation must override is what makes it one of the kind."""

    def __init__(self, kind: str, base: type[Backend], group: str) -> None:
        super().__init__(kind, group=group)
        self.base = base


class BackendConfig(BaseModel):
    """``{id: NAME, params: {...}}``; the registry a field uses is given by its subclass."""

    model_config = ConfigDict(extra="forbid")
    registry: ClassVar[Registry[Any]]

    id: str
    params: dict[str, Any] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _known(self) -> BackendConfig:
        cls = self.registry.load(self.id)  # unknown id: RegistryError lists the known ones
        try:
            cls.Params.model_validate(self.params)
        except ValidationError as exc:
            raise ValueError(format_validation_error(exc, f"params ({self.id})")) from None
        return self

    def build(self) -> Any:
        cls = self.registry.load(self.id)
        try:
            return cls(cls.Params.model_validate(self.params))
        except ValidationError as exc:
            raise ConfigError(format_validation_error(exc, f"backend {self.id} params")) from None
