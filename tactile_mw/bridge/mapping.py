"""The YAML mapping of a YARP bridge, and the conversion between typed messages and YARP values.

A mapping lists links; each mirrors one YARP port into one tactile-mw port or back::

    name: yarp_bridge                 # the bridge's name in `tmw list`
    links:
      - yarp: /tmw/ticks:o            # the YARP port the bridge opens under this name
        direction: to_yarp            # tactile-mw -> YARP (or from_yarp)
        tmw: /ticker/ticks            # the tactile-mw port
        type: tmw.Tick                # the message type, by schema name
        carrier: bottle               # bottle (one element per field) or vector (doubles)
        fields: [count, values]       # the message fields, in the order of the YARP values
        connect: /scope:i             # optional: a YARP port the bridge keeps connected to this one
        fixed: {label: from-yarp}     # from_yarp only: values of fields the YARP side does not carry
        shapes: {taxels: [12, -1]}    # from_yarp only: the shape of an array field (-1: the rest)

In a Bottle each field is one element: a number, a string, or a list for an array field (flattened); a
``None`` is an empty list. In a Vector every field is numeric: a scalar takes one double, an array field
(only the last one) takes the rest. Conversion is pure Python on lists, so it is tested without YARP.
"""

from __future__ import annotations

import builtins
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from tactile_mw.config import format_validation_error, read_yaml, validate_model
from tactile_mw.errors import ConfigError, MessageError, RegistryError
from tactile_mw.messages import Array, Message, message_type
from tactile_mw.names import check_port_name

Direction = Literal["to_yarp", "from_yarp"]
Carrier = Literal["bottle", "vector"]
Scalar = int | float | str | bool | None
NUMERIC = (int, float, bool)


def array_fields(msg_type: type[Message]) -> dict[str, Array]:
    """The array fields of a message type and their constraints."""
    found = {}
    for name, info in msg_type.model_fields.items():
        for meta in info.metadata:
            if isinstance(meta, Array):
                found[name] = meta
    return found


class Link(BaseModel):
    """One YARP port mirrored into one tactile-mw port (or back)."""

    model_config = ConfigDict(extra="forbid")

    yarp: str = Field(description="the YARP port the bridge opens")
    direction: Direction
    tmw: str = Field(description="the tactile-mw port")
    type: str = Field(description="the message type's schema name, e.g. tmw.Tick")
    carrier: Carrier = "bottle"
    fields: list[str] = Field(min_length=1)
    connect: str | None = Field(default=None, description="a YARP port kept connected to this one")
    fixed: dict[str, Any] = Field(default_factory=dict)
    shapes: dict[str, list[int]] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _consistent(self) -> Link:
        for name in (self.yarp, *([self.connect] if self.connect else [])):
            if not name.startswith("/") or " " in name:
                raise ValueError(f"YARP port {name!r} must start with / and hold no spaces")
        check_port_name(self.tmw)
        if self.direction == "to_yarp" and (self.fixed or self.shapes):
            raise ValueError("fixed and shapes apply to from_yarp links only")
        return self

    @property
    def msg_type(self) -> builtins.type[Message]:  # the field ``type`` shadows the builtin in this class
        return message_type(self.type)

    def check_against_type(self, where: str) -> None:
        """Fields exist, fit the carrier, and (from YARP) every required field gets a value."""
        try:
            msg_type = self.msg_type
        except RegistryError as exc:
            raise ConfigError(f"{where}.type: {exc}") from None
        known = set(msg_type.model_fields) - {"seq", "stamp"}
        arrays = array_fields(msg_type)
        for name in [*self.fields, *self.fixed, *self.shapes]:
            if name not in known:
                raise ConfigError(
                    f"{where}: {self.type} has no field {name!r}; its fields are {', '.join(sorted(known))}"
                )
        for name in self.shapes:
            if name not in arrays:
                raise ConfigError(f"{where}.shapes: {name!r} is not an array field of {self.type}")
        if self.carrier == "vector":
            for name in self.fields[:-1]:
                if name in arrays:
                    raise ConfigError(
                        f"{where}.fields: in a vector only the last field may be an array ({name!r} is one)"
                    )
            for name in self.fields:
                annotation = msg_type.model_fields[name].annotation
                if name not in arrays and annotation not in NUMERIC:
                    raise ConfigError(f"{where}.fields: {name!r} is not numeric; a vector carries doubles")
        if self.direction == "from_yarp":
            covered = set(self.fields) | set(self.fixed)
            missing = [n for n in known - covered if msg_type.model_fields[n].is_required()]
            if missing:
                raise ConfigError(
                    f"{where}: {self.type} needs {', '.join(sorted(missing))}; add them to fields or fixed"
                )

    # -- conversion ---------------------------------------------------------------------------------
    def to_values(self, msg: Message) -> list[Any]:
        """The YARP values of a message: one per field (bottle) or a flat list of numbers (vector)."""
        values: list[Any] = []
        for name in self.fields:
            value = getattr(msg, name)
            if isinstance(value, np.ndarray):
                flat = value.ravel().tolist()
                if self.carrier == "vector":
                    values.extend(float(v) for v in flat)
                else:
                    values.append(flat)
            elif self.carrier == "vector":
                values.append(float(value))
            else:
                values.append([] if value is None else value)
        return values

    def from_values(self, values: Sequence[Any]) -> Message:
        """The message a list of YARP values makes; raises :class:`MessageError` saying what is wrong."""
        arrays = array_fields(self.msg_type)
        data: dict[str, Any] = dict(self.fixed)
        if self.carrier == "vector":
            last_is_array = self.fields[-1] in arrays
            scalars = self.fields[:-1] if last_is_array else self.fields
            if len(values) < len(scalars) or (not last_is_array and len(values) != len(scalars)):
                raise MessageError(
                    f"{self.yarp}: a vector of {len(values)} values, the mapping needs "
                    f"{len(scalars)}{' or more' if last_is_array else ''}"
                )
            data.update(zip(scalars, values, strict=False))
            if last_is_array:
                data[self.fields[-1]] = list(values[len(scalars) :])
        else:
            if len(values) != len(self.fields):
                raise MessageError(
                    f"{self.yarp}: a bottle of {len(values)} values, the mapping needs {len(self.fields)} "
                    f"({' '.join(self.fields)})"
                )
            for name, value in zip(self.fields, values, strict=True):
                # An empty list is how a bottle carries None.
                data[name] = None if value == [] and name not in arrays else value
        for name, array in arrays.items():
            if name in data and name in self.fields:
                data[name] = self._array(name, data[name], array)
        try:
            return self.msg_type.model_validate(data)
        except ValidationError as exc:
            detail = format_validation_error(exc, self.type).removeprefix("invalid config: ")
            raise MessageError(f"{self.yarp}: {detail}") from None

    def _array(self, name: str, values: Any, array: Array) -> np.ndarray:
        """YARP's numbers (doubles, from a Vector) as the field's dtype, refusing what does not fit."""
        try:
            raw = np.asarray(values)
            if name in self.shapes:
                raw = raw.reshape(self.shapes[name])
        except ValueError as exc:
            raise MessageError(f"{self.yarp}: field {name!r} does not fit its shape: {exc}") from None
        target = array.np_dtype
        if raw.dtype.kind not in "biuf" or raw.size == 0:
            return raw
        if target.kind in "iu":
            info = np.iinfo(target)
            if (raw != np.round(raw)).any() or raw.min() < info.min or raw.max() > info.max:
                raise MessageError(
                    f"{self.yarp}: field {name!r} needs whole numbers in "
                    f"[{info.min}, {info.max}] ({array.dtype})"
                )
        return raw.astype(target)


class BridgeMapping(BaseModel):
    model_config = ConfigDict(extra="forbid")

    name: str = "yarp_bridge"
    links: list[Link] = Field(min_length=1)
    name_server_timeout_s: float = Field(default=3.0, gt=0)
    retry_s: float = Field(default=1.0, gt=0, description="time between reconnection attempts")

    @model_validator(mode="after")
    def _unique(self) -> BridgeMapping:
        yarp_names = [link.yarp for link in self.links]
        if len(set(yarp_names)) != len(yarp_names):
            raise ValueError("each link needs a YARP port of its own")
        return self


def load_mapping(source: Path | Mapping[str, Any]) -> BridgeMapping:
    """A mapping from its YAML file (or data), checked against the message types; names the bad field."""
    data = read_yaml(source) if isinstance(source, Path) else dict(source)
    mapping = validate_model(BridgeMapping, data, "mapping")
    for index, link in enumerate(mapping.links):
        link.check_against_type(f"mapping.links.{index}")
    return mapping
