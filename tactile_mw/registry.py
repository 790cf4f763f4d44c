"""Registries of implementations keyed by name, with lazy ``"package.module:Attr"`` entry points.

Used for modules (``tmw run NAME``) and for hardware backends chosen in config
(``backend: {id: sim, params: {...}}``). An unknown name answers with the known ones and close matches;
a missing optional dependency answers with the install line the entry declares.
"""

from __future__ import annotations

import difflib
import importlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any, Generic, TypeVar

from tactile_mw.errors import RegistryError

T = TypeVar("T")


def load_object(path: str) -> Any:
    """Import ``"package.module:Attr"``; raises :class:`RegistryError` saying what failed."""
    module_name, sep, attr = path.partition(":")
    if not sep or not module_name or not attr:
        raise RegistryError(f"{path!r} is not of the form 'package.module:Name'")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        raise RegistryError(f"cannot import {module_name!r} for {path!r}: {exc}") from None
    try:
        obj = module
        for part in attr.split("."):
            obj = getattr(obj, part)
    except AttributeError:
        raise RegistryError(f"{module_name!r} has no {attr!r}") from None
    return obj


@dataclass
class Spec(Generic[T]):
    """One registered implementation: where it lives and what to install if its import fails."""

    name: str
    entry_point: str | Callable[..., T]
    install_hint: str | None = None
    defaults: dict[str, Any] = field(default_factory=dict)

    def load(self) -> Any:
        if not isinstance(self.entry_point, str):
            return self.entry_point
        module_name = self.entry_point.partition(":")[0]
        try:
            return load_object(self.entry_point)
        except RegistryError as exc:
            if self.install_hint and module_name:
                raise RegistryError(f"{self.name}: {exc}. Install it with: {self.install_hint}") from None
            raise


class Registry(Generic[T]):
    """Names to implementations. ``group`` also reads Python entry points of that group on first use."""

    def __init__(self, kind: str, group: str | None = None) -> None:
        self.kind = kind
        self.group = group
        self._specs: dict[str, Spec[T]] = {}
        self._loaded_entry_points = group is None

    def register(
        self,
        name: str,
        entry_point: str | Callable[..., T],
        *,
        install_hint: str | None = None,
        defaults: dict[str, Any] | None = None,
    ) -> None:
        if name in self._specs and self._specs[name].entry_point != entry_point:
            raise RegistryError(f"{self.kind} {name!r} is registered twice")
        self._specs[name] = Spec(name, entry_point, install_hint, dict(defaults or {}))

    def _discover(self) -> None:
        if self._loaded_entry_points:
            return
        self._loaded_entry_points = True
        for ep in entry_points(group=self.group or ""):
            self._specs.setdefault(ep.name, Spec(ep.name, ep.value))

    def names(self) -> list[str]:
        self._discover()
        return sorted(self._specs)

    def spec(self, name: str) -> Spec[T]:
        self._discover()
        try:
            return self._specs[name]
        except KeyError:
            pass
        if ":" in name:  # a direct "package.module:Class" path
            return Spec(name, name)
        close = difflib.get_close_matches(name, self._specs, n=3)
        hint = f" Did you mean: {', '.join(close)}?" if close else ""
        known = ", ".join(sorted(self._specs)) or "none registered"
        raise RegistryError(f"{self.kind} {name!r} doesn't exist.{hint} Known: {known}")

    def load(self, name: str) -> Any:
        return self.spec(name).load()

    def make(self, name: str, **kwargs: Any) -> T:
        spec = self.spec(name)
        factory = spec.load()
        return factory(**{**spec.defaults, **kwargs})

    def __contains__(self, name: object) -> bool:
        self._discover()
        return name in self._specs

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())
