"""Typed messages and their wire codec.

A message type is a pydantic model deriving from :class:`Message`. Plain fields (numbers, strings, lists,
nested models) travel as JSON; numpy array fields, declared with :class:`Array`, travel as raw bytes with
their dtype and shape. Every sample carries its schema name and version, a sequence number and a
timestamp. The format is documented in ``docs/wire-format.md`` so that any Zenoh client can read it.

Frame layout (all little endian)::

    b"TMW3" | u32 header length | u64 seq | f64 stamp | u64 source | header (UTF-8 JSON) | array bytes ...

Header: ``{"schema": str, "version": int, "fields": {...},
"arrays": {name: {"dtype": str, "shape": [int, ...], "offset": int, "nbytes": int}}}``; offsets count
from the first byte after the header. A frame is exact: the arrays lie end to end from that byte and the
last one ends where the frame ends, so every byte of a frame is declared by its prefix or its header.
``source`` names the publisher (0: none, a frame encoded outside a port); ports use it with ``seq`` to
refuse duplicates.
"""

from __future__ import annotations

import functools
import math
import os
import struct
import time
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from types import ModuleType
from typing import Any, ClassVar, NamedTuple, TypeVar

import annotated_types
import numpy as np
import pydantic_core
from pydantic import BaseModel, ConfigDict, ValidationError, create_model
from pydantic_core import core_schema

from tactile_mw.errors import DecodeError, MessageError, RegistryError

MAGIC = b"TMW3"
# magic, header length, sequence number, stamp, source: fixed and binary, so the JSON header of a steady
# stream is the same bytes in every sample.
_FIXED = struct.Struct("<4sIQdQ")
_SEQ_STAMP = struct.Struct("<IQd")
_PREFIX = _FIXED.size
_HEADER_KEYS = frozenset(["schema", "version", "fields", "arrays"])
_ARRAY_KEYS = frozenset(["dtype", "shape", "offset", "nbytes"])
MAX_HEADER_BYTES = 1 << 20
_PLAIN_TYPES = frozenset([str, int, float, bool, type(None)])


def _load_compiled() -> ModuleType | None:
    """The compiled hot path (``tactile_mw/_fast.c``), unless it was not built or ``TMW_PURE_PYTHON`` is set.

    Both paths decide everything alike (the compiled one hands every case but the common one back to the
    Python code); the compiled one only takes less time per sample.
    """
    if os.environ.get("TMW_PURE_PYTHON", "") not in ("", "0"):
        return None
    try:
        from tactile_mw import _fast
    except ImportError:
        return None
    return _fast


#: The compiled hot path, or None; read when a port or codec accessor is made, so tests may switch it.
COMPILED = _load_compiled()


@dataclass(frozen=True)
class Array:
    """Constraint for a numpy array field: ``Annotated[np.ndarray, Array("uint8", (12, None))]``.

    ``shape`` entries of ``None`` accept any length on that axis; ``shape=None`` accepts any rank.
    Float arrays reject NaN and infinity unless ``allow_nonfinite`` is set.
    """

    dtype: str
    shape: tuple[int | None, ...] | None = None
    allow_nonfinite: bool = False

    @property
    def np_dtype(self) -> np.dtype[Any]:
        # Little endian on the wire whatever the host, so other languages read it without guessing.
        wire = _WIRE_DTYPES.get(self.dtype)
        if wire is None:
            wire = _WIRE_DTYPES[self.dtype] = np.dtype(self.dtype).newbyteorder("<")
        return wire

    def _fits(self, shape: tuple[int, ...]) -> bool:
        want = self.shape
        if want is None:
            return True
        if len(shape) != len(want):
            return False
        for wanted, got in zip(want, shape, strict=True):
            if wanted is not None and wanted != got:
                return False
        return True

    def check(self, value: Any, field: str) -> np.ndarray:
        # Every message built in a loop comes here: the common case (an array of the right dtype and
        # shape) is decided with the fewest calls, the rest below.
        wire = self.np_dtype
        if type(value) is not np.ndarray or value.dtype != wire:
            value = self._convert(value, field, wire)
        if not self._fits(value.shape):
            raise ValueError(
                f"field {field!r} needs shape {_shape_text(self.shape or ())}, got {tuple(value.shape)}"
            )
        if not self.allow_nonfinite and wire.kind in "fc" and value.size and not np.isfinite(value).all():
            raise ValueError(f"field {field!r} holds NaN or infinity")
        return value

    def _convert(self, value: Any, field: str, wire: np.dtype[Any]) -> np.ndarray:
        if not isinstance(value, np.ndarray):
            try:
                value = np.asarray(value, dtype=wire)
            except (TypeError, ValueError, OverflowError) as exc:
                raise ValueError(f"field {field!r} needs an array of {self.dtype}: {exc}") from exc
        if value.dtype != wire:
            if not np.can_cast(value.dtype, wire, casting="same_kind"):
                raise ValueError(f"field {field!r} needs dtype {self.dtype}, got {value.dtype}")
            value = value.astype(wire)
        return value

    def __get_pydantic_core_schema__(self, source: Any, handler: Any) -> core_schema.CoreSchema:
        def validate(value: Any, info: core_schema.ValidationInfo) -> np.ndarray:
            return self.check(value, info.field_name or "array")

        # Compiled, the common case runs no Python frame; every other value reaches ``validate``.
        checker: Any = validate
        if COMPILED is not None:
            checker = COMPILED.ArrayCheck(self.np_dtype, self.shape, not self.allow_nonfinite, validate)
        return core_schema.with_info_plain_validator_function(
            checker,
            serialization=core_schema.plain_serializer_function_ser_schema(
                lambda a: a.tolist(), when_used="json"
            ),
        )

    def __get_pydantic_json_schema__(self, schema: Any, handler: Any) -> dict[str, Any]:
        return {
            "type": "array",
            "x-dtype": self.dtype,
            "x-shape": None if self.shape is None else list(self.shape),
        }


_WIRE_DTYPES: dict[str, np.dtype[Any]] = {}


def _shape_text(shape: Sequence[int | None]) -> str:
    return "(" + ", ".join("any" if s is None else str(s) for s in shape) + ")"


class Message(BaseModel):
    """Base of every message type.

    Subclasses set ``schema_name`` (dotted, e.g. ``"tactile.Tap"``) and ``schema_version``. ``seq`` and
    ``stamp`` are filled by the publisher (sequence per port, wall-clock seconds) unless set by the user.
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, arbitrary_types_allowed=True)

    schema_name: ClassVar[str] = ""
    schema_version: ClassVar[int] = 1
    _array_fields: ClassVar[dict[str, Array]] = {}
    _header_start: ClassVar[bytes] = b""
    _codec: ClassVar[_Codec]
    _build: ClassVar[Any] = None

    def __init__(self, /, **data: Any) -> None:
        # Compiled, values that are already what pydantic would keep (exact ints, finite floats, arrays of
        # the wire dtype and shape, ...) are set without its validator, whose outcome for them is known;
        # every other call, refusals included, is pydantic's.
        build = type(self)._build
        if build is None or not build(self, data):
            super().__init__(**data)

    # It decides as pydantic's own __init__ does: pydantic may treat it as that one, so model_validate
    # keeps validating in place rather than calling it (a "custom init" would).
    __init__.__pydantic_base_init__ = True  # type: ignore[attr-defined]

    seq: int = 0
    stamp: float = 0.0

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if not cls.__dict__.get("schema_name"):
            cls.schema_name = f"{cls.__module__}.{cls.__qualname__}"

    @classmethod
    def __pydantic_init_subclass__(cls, **kwargs: Any) -> None:
        super().__pydantic_init_subclass__(**kwargs)
        cls._codec = _Codec.of(cls)
        cls._array_fields = cls._codec.arrays
        cls._build = _builder(cls, cls._codec)
        # How encode() begins every header of this type: lets screen() skip parsing our own frames.
        cls._header_start = f'{{"schema":"{cls.schema_name}","version":{cls.schema_version},'.encode()
        register_message(cls)

    @classmethod
    def schema_id(cls) -> str:
        """``name/version``, the string that travels in the Zenoh encoding of every sample."""
        return f"{cls.schema_name}/{cls.schema_version}"

    def to_jsonable(self) -> dict[str, Any]:
        """The message as plain JSON-compatible data (arrays become nested lists)."""
        return self.model_dump(mode="json")


M = TypeVar("M", bound=Message)


#: The field types whose exact instances pydantic keeps as they are.
_BUILD_KINDS: dict[Any, int] = {int: 0, float: 1, bool: 2, str: 3}
_ARRAY_KIND = 4
#: The constraints a builder checks, in its order: >=, >, <=, <.
_BOUNDS = (annotated_types.Ge, annotated_types.Gt, annotated_types.Le, annotated_types.Lt)
#: Config keys under which pydantic would change or refuse a value it otherwise keeps, or a default.
_CHANGING_CONFIG = (
    "str_strip_whitespace",
    "str_to_lower",
    "str_to_upper",
    "str_min_length",
    "str_max_length",
    "validate_default",
    "populate_by_name",
)
_REQUIRED = object()


def _builder(cls: type[Message], codec: _Codec) -> Any:
    """The compiled builder of ``cls``'s messages (``_fast.Builder``), or None where pydantic builds them
    all: no compiled path, or a type whose validation could change a value of a field's own type or
    depend on more than each value (validators, aliases, default factories, unions, containers, ...)."""
    config = cls.model_config
    if COMPILED is None or not codec.direct or not cls.__pydantic_complete__:
        return None
    if any(config.get(key) for key in _CHANGING_CONFIG):
        return None
    fields = []
    for name, info in cls.model_fields.items():
        default = info.default
        if (
            info.alias is not None
            or info.validation_alias is not None
            or info.default_factory is not None
            or info.validate_default
            or not (default is pydantic_core.PydanticUndefined or type(default) in _PLAIN_TYPES)
        ):
            return None
        spec = codec.arrays.get(name)
        if spec is not None:
            if len(info.metadata) != 1:
                return None
            check = COMPILED.ArrayCheck(spec.np_dtype, spec.shape, not spec.allow_nonfinite, None)
            kind: tuple[Any, ...] = (_ARRAY_KIND, False, (None,) * 4, None, check)
        else:
            plain = _plain_kind(info.annotation, info.metadata)
            if plain is None:
                return None
            kind = plain
        required = default is pydantic_core.PydanticUndefined
        fields.append((name, kind[0], kind[1], _REQUIRED if required else default, *kind[2:]))
    return COMPILED.Builder(cls, tuple(fields), _REQUIRED, not config.get("allow_inf_nan", True))


def _plain_kind(annotation: Any, metadata: list[Any]) -> tuple[Any, ...] | None:
    """(kind, nullable, bounds, literal values, None) of a plain field a builder can check, or None."""
    nullable = False
    args = typing.get_args(annotation)
    union = typing.get_origin(annotation) in (typing.Union, types.UnionType)
    if union and len(args) == 2 and type(None) in args:
        nullable = True
        annotation = args[0] if args[1] is type(None) else args[1]
    allowed = None
    if typing.get_origin(annotation) is typing.Literal:
        values = typing.get_args(annotation)
        if not values or not all(type(v) is str for v in values):
            return None
        allowed, annotation = frozenset(values), str
    kind = _BUILD_KINDS.get(annotation)
    if kind is None:
        return None
    bounds: list[Any] = [None] * 4
    for meta in metadata:
        slot = next((i for i, bound in enumerate(_BOUNDS) if type(meta) is bound), None)
        if slot is None or annotation not in (int, float):
            return None
        value = getattr(meta, ("ge", "gt", "le", "lt")[slot])
        # Compared as pydantic compares: an int exactly, a float as a double (which an int beyond 2**53
        # may not be).
        if not (type(value) is int and (annotation is int or abs(value) <= 2**53)) and not (
            annotation is float and type(value) is float
        ):
            return None
        bounds[slot] = value
    return (kind, nullable, tuple(bounds), allowed, None)


_REGISTRY: dict[str, type[Message]] = {}


def register_message(cls: type[Message]) -> None:
    """Make a type findable by schema name (decoders of unknown ports, ``tmw echo``)."""
    _REGISTRY[cls.schema_name] = cls


def message_type(schema_name: str) -> type[Message]:
    """The registered type for ``schema_name``; raises with the close matches when unknown."""
    try:
        return _REGISTRY[schema_name]
    except KeyError:
        import difflib

        close = difflib.get_close_matches(schema_name, list(_REGISTRY), n=3)
        hint = f" Did you mean: {', '.join(close)}?" if close else ""
        raise RegistryError(
            f"message type {schema_name!r} is not known in this process.{hint} "
            "Import the package that defines it."
        ) from None


def encode(msg: Message, *, seq: int | None = None, stamp: float | None = None, source: int = 0) -> bytes:
    """Encode ``msg`` into one frame; ``seq`` and ``stamp`` replace the message's own when given.

    ``source`` is the publisher's id (docs/wire-format.md); 0, the default, says the frame has none.
    """
    values = msg.__dict__
    return encoder(type(msg))(
        msg, values["seq"] if seq is None else seq, values["stamp"] if stamp is None else stamp, source
    )


def new_source() -> int:
    """A fresh publisher id: random, 64 bits, never 0 (which means "no publisher")."""
    while True:
        source = int.from_bytes(os.urandom(8), "little")
        if source:
            return source


def _fixed(head: bytes, seq: int, stamp: float, source: int, schema: str) -> bytes:
    if not math.isfinite(stamp):
        raise MessageError(f"{schema} cannot be encoded: stamp {stamp} is not finite")
    if not 0 <= source < 1 << 64:
        raise MessageError(f"{schema} cannot be encoded: source {source} is not in 0 .. 2**64 - 1")
    try:
        return _FIXED.pack(MAGIC, len(head), seq, stamp, source)
    except struct.error:
        raise MessageError(f"{schema} cannot be encoded: seq {seq} is not in 0 .. 2**64 - 1") from None


def _header_json(
    schema: str, version: int, fields: dict[str, Any], arrays: dict[str, np.ndarray]
) -> tuple[bytes, list[bytes]]:
    """The header of docs/wire-format.md and the array blobs it describes; ``arrays`` are little endian."""
    array_meta: dict[str, dict[str, Any]] = {}
    blobs: list[bytes] = []
    offset = 0
    for name, arr in arrays.items():
        blob = arr.tobytes()
        array_meta[name] = {
            "dtype": arr.dtype.str,
            "shape": list(arr.shape),
            "offset": offset,
            "nbytes": len(blob),
        }
        blobs.append(blob)
        offset += len(blob)
    header = {"schema": schema, "version": version, "fields": fields, "arrays": array_meta}
    try:
        # NaN becomes null, which no float field accepts: a non-finite value never passes silently.
        return pydantic_core.to_json(header, inf_nan_mode="null"), blobs
    except (TypeError, ValueError, pydantic_core.PydanticSerializationError) as exc:
        raise MessageError(f"{schema} cannot be encoded: {exc}") from exc


def encode_frame(frame: Frame) -> bytes:
    """The frame's bytes again (replay of a recording); no type is needed."""
    little = {name: arr.astype(arr.dtype.newbyteorder("<"), copy=False) for name, arr in frame.arrays.items()}
    head, blobs = _header_json(frame.schema, frame.version, frame.fields, little)
    return b"".join([_fixed(head, frame.seq, frame.stamp, frame.source, frame.schema), head, *blobs])


@dataclass(frozen=True)
class Frame:
    """A decoded frame before it is bound to a type: what ``tmw echo`` shows for any sample."""

    schema: str
    version: int
    seq: int
    stamp: float
    fields: dict[str, Any]
    arrays: dict[str, np.ndarray]
    #: The publisher's id from the prefix; 0 when the frame names none.
    source: int = 0


def decode_frame(data: bytes | bytearray | memoryview) -> Frame:
    """Parse a frame without knowing its type; every check of sizes and layout happens here."""
    if not isinstance(data, bytes):
        data = bytes(data)
    body_start, seq, stamp = _prefix(data)
    header = _header(data, body_start)
    schema, version, fields, array_meta = _header_parts(header)
    arrays = _decode_arrays(array_meta, data, body_start)
    return Frame(schema, version, seq, stamp, fields, arrays, _FIXED.unpack_from(data)[4])


def _prefix(data: bytes) -> tuple[int, int, float]:
    """Where the array data begin, the sequence number and the stamp, once the fixed prefix is checked."""
    size = len(data)
    if size >= 4 and not data.startswith(MAGIC):
        if data.startswith(MAGIC[:3]):
            raise DecodeError(
                "not-a-frame",
                f"wire format {data[3:4].decode(errors='replace')}, this reader knows "
                f"{MAGIC[3:].decode()}: run the same tactile-mw release in every process",
            )
        raise DecodeError("not-a-frame", f"starts with {data[:4]!r}, not {MAGIC!r}")
    if size < _PREFIX:
        raise DecodeError("truncated", f"{size} bytes is shorter than the {_PREFIX}-byte prefix")
    _, head_len, seq, stamp, _source = _FIXED.unpack_from(data)
    if head_len > MAX_HEADER_BYTES or _PREFIX + head_len > size:
        raise DecodeError("truncated", f"header of {head_len} bytes does not fit in {size} bytes")
    if not math.isfinite(stamp):
        raise DecodeError("bad-header", "stamp is not finite")
    return _PREFIX + head_len, seq, stamp


def _header(data: bytes, body_start: int) -> dict[str, Any]:
    # Exactly one JSON object fills the declared length: no bytes before or after it, not even blanks.
    if data[_PREFIX : _PREFIX + 1] != b"{" or data[body_start - 1 : body_start] != b"}":
        raise DecodeError("bad-header", "the header is not exactly one JSON object, '{' to '}'")
    try:
        header = pydantic_core.from_json(data[_PREFIX:body_start], allow_inf_nan=False)
    except ValueError as exc:
        raise DecodeError("bad-header", f"header is not JSON: {exc}") from None
    if not isinstance(header, dict):
        raise DecodeError("bad-header", "header is not a JSON object")
    return header


def _header_parts(header: dict[str, Any]) -> tuple[str, int, dict[str, Any], dict[str, Any]]:
    try:
        schema = header["schema"]
        version = header["version"]
        fields = header["fields"]
        array_meta = header["arrays"]
    except KeyError as exc:
        raise DecodeError("bad-header", f"header misses {exc.args[0]!r}") from None
    if not (
        type(schema) is str and type(version) is int and type(fields) is dict and type(array_meta) is dict
    ):
        raise DecodeError("bad-header", "header fields have the wrong JSON types")
    if len(header) != len(_HEADER_KEYS):
        raise DecodeError("bad-header", f"header has unknown keys {sorted(header.keys() - _HEADER_KEYS)}")
    return schema, version, fields, array_meta


class _ArraySpec(NamedTuple):
    name: str
    dtype: np.dtype[Any]
    shape: tuple[int, ...]
    offset: int
    nbytes: int


def _decode_arrays(array_meta: dict[str, Any], data: bytes, body_start: int) -> dict[str, np.ndarray]:
    """Every array the header describes, once their descriptors are checked to tile the rest of the frame
    exactly: end to end from its first byte after the header, the last one ending with the frame."""
    specs = [_array_spec(name, meta) for name, meta in array_meta.items()]
    end = 0
    for spec in sorted(specs, key=lambda spec: (spec.offset, spec.nbytes)):
        if spec.offset != end:
            raise DecodeError(
                "bad-array",
                f"array {spec.name!r} starts at byte {spec.offset}, not {end}: arrays lie end to end",
            )
        end += spec.nbytes
    body = len(data) - body_start
    if end > body:
        raise DecodeError(
            "truncated", f"the arrays take {end} bytes, the sample holds {body} after its header"
        )
    if end < body:
        raise DecodeError("trailing-bytes", f"{body - end} bytes follow the last array the header declares")
    return {
        spec.name: np.frombuffer(
            data, dtype=spec.dtype, count=spec.nbytes // spec.dtype.itemsize, offset=body_start + spec.offset
        ).reshape(spec.shape)
        for spec in specs
    }


def _array_spec(name: str, meta: Any) -> _ArraySpec:
    try:
        if meta.keys() != _ARRAY_KEYS:
            raise ValueError(f"keys {sorted(meta)}, not {sorted(_ARRAY_KEYS)}")
        dtype = _dtype(meta["dtype"])
        shape = tuple([_count(s) for s in meta["shape"]])
        offset = _count(meta["offset"])
        nbytes = _count(meta["nbytes"])
    except (AttributeError, KeyError, TypeError, ValueError) as exc:
        raise DecodeError("bad-array", f"array {name!r} has a bad descriptor: {exc}") from None
    if dtype.kind not in "biufc" or dtype.itemsize == 0:
        raise DecodeError("bad-array", f"array {name!r} has unsupported dtype {dtype}")
    if offset < 0 or min(shape, default=0) < 0:
        raise DecodeError("bad-array", f"array {name!r} has a negative size or offset")
    if math.prod(shape) * dtype.itemsize != nbytes:
        raise DecodeError("bad-array", f"array {name!r}: {nbytes} bytes do not make shape {shape} of {dtype}")
    return _ArraySpec(name, dtype, shape, offset, nbytes)


def _count(value: Any) -> int:
    """A size or offset of an array descriptor: a JSON integer, nothing that merely converts to one."""
    if type(value) is not int:
        raise TypeError(f"{value!r} is not an integer")
    return value


_DTYPES: dict[str, np.dtype[Any]] = {}


def _dtype(text: str) -> np.dtype[Any]:
    dtype = _DTYPES.get(text)
    if dtype is None:
        if not isinstance(text, str):
            raise TypeError("dtype must be a string")
        dtype = np.dtype(text)
        if len(_DTYPES) < 64:  # bounded: senders choose these strings
            _DTYPES[text] = dtype
    return dtype


def screen(data: bytes, cls: type[Message]) -> None:
    """The cheap checks of a frame (prefix, header, schema and version) without building anything.

    Raises :class:`DecodeError` as :func:`decode` would; a frame that passes may still fail full decoding.
    """
    if data.startswith(MAGIC) and data.startswith(cls._header_start, _PREFIX):
        return  # written by this library's encoder for this type: no need to parse the header here
    header = _header(data, _prefix(data)[0])
    if header.get("schema") != cls.schema_name:
        raise DecodeError(
            "wrong-schema", f"got {header.get('schema')!r}, this port carries {cls.schema_name!r}"
        )
    if header.get("version") != cls.schema_version:
        raise DecodeError(
            "wrong-version", f"version {header.get('version')!r}, this port reads {cls.schema_version}"
        )


def decode(data: bytes | bytearray | memoryview, cls: type[M]) -> M:
    """Decode a frame into ``cls``; raises :class:`DecodeError` with a stable ``reason`` on any mismatch."""
    if not isinstance(data, bytes):
        data = bytes(data)
    return decoder(cls)(data)


def encoder(cls: type[M]) -> Callable[[M, int, float, int], bytes]:
    """``encode(msg, seq, stamp, source)`` for one type, looked up once: what a publisher calls for every
    sample."""
    codec = cls._codec
    return codec.compiled().encode if COMPILED is not None else codec.encode


def decoder(cls: type[M]) -> Callable[[bytes], M]:
    """``decode(data)`` for one type and ``bytes`` only, looked up once: what a subscriber calls."""
    codec = cls._codec
    # Types that never cache a layout would only pass through the compiled decoder on their way back.
    return codec.compiled().decode if COMPILED is not None and codec.direct else codec.decode


def bind(frame: Frame, cls: type[M]) -> M:
    """Validate a parsed frame against ``cls``."""
    return _bind(cls, frame.schema, frame.version, frame.seq, frame.stamp, dict(frame.fields), frame.arrays)


def _bind(
    cls: type[M],
    schema: str,
    version: int,
    seq: int,
    stamp: float,
    fields: dict[str, Any],
    arrays: dict[str, np.ndarray],
) -> M:
    if schema != cls.schema_name:
        raise DecodeError("wrong-schema", f"got {schema!r}, this port carries {cls.schema_name!r}")
    if version != cls.schema_version:
        raise DecodeError(
            "wrong-version", f"{schema} version {version}, this port reads version {cls.schema_version}"
        )
    expected_arrays = cls._array_fields.keys()
    if arrays.keys() != expected_arrays:
        raise DecodeError("wrong-fields", f"arrays {sorted(arrays)} do not match {sorted(expected_arrays)}")
    data = fields  # freshly parsed (or copied by bind): ours to fill
    data.update(arrays)
    data["seq"] = seq
    data["stamp"] = stamp
    try:
        return cls.model_validate(data)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "message"
        raise DecodeError("invalid", f"{where}: {first['msg']}") from None


_CACHE_ENTRIES = 64
# Larger headers (long strings in plain fields) are not kept: a sender could otherwise fill memory.
_CACHE_HEAD_BYTES = 4096
_object_setattr = object.__setattr__


_ARRAYS_AT = b',"arrays":'

_K = TypeVar("_K")
_V = TypeVar("_V")


def _bounded(cache: dict[_K, _V]) -> dict[_K, _V]:
    """``cache``, emptied first if it is full: a sender of ever new layouts cannot fill memory."""
    if len(cache) >= _CACHE_ENTRIES:
        cache.clear()
    return cache


def _json_or_empty(fields: dict[str, Any]) -> bytes:
    try:
        return pydantic_core.to_json(fields, inf_nan_mode="null")
    except (TypeError, ValueError, pydantic_core.PydanticSerializationError):
        return b""


class _Shape(NamedTuple):
    """Where each array of a header lies, whatever its plain fields say: (name, dtype, shape, offset,
    finite) per array, and the bytes they take after the header."""

    arrays: tuple[tuple[str, np.dtype[Any], tuple[int, ...], int, bool], ...]
    end: int


class _Layout(NamedTuple):
    """What a header said, checked once: the validated plain fields and where each array lies.

    A tuple, read as such by the compiled decoder: ``arrays`` holds (name, dtype, shape, offset, finite).
    """

    fields: dict[str, Any]
    arrays: tuple[tuple[str, np.dtype[Any], tuple[int, ...], int, bool], ...]
    end: int  # bytes the arrays take after the header: exactly what the frame holds after it


class _Codec:
    """Encoding and decoding of one message type, with caches for the common case of a steady layout.

    A sensor stream sends the same header again and again: only ``seq``, ``stamp`` (both outside the JSON)
    and the array bytes change. So the encoder keeps the header bytes per (plain field values, array
    dtypes and shapes), and the decoder keeps, per header bytes, the validated plain fields and the array
    layout. A message is then built directly from checked parts, skipping pydantic's per-field validation,
    whose outcome for the same header is already known. Types whose validation could depend on more than
    each field's own value (model or field validators, ``model_post_init``, private attributes, extra
    constraints on an array field) or that keep extra fields always take the full path.
    """

    def __init__(self, cls: type[Message], arrays: dict[str, Array], plain: list[str], direct: bool) -> None:
        self.cls = cls
        self.arrays = arrays
        self.array_names = list(arrays)
        self.plain = plain
        self.direct = direct
        self.field_names = list(cls.model_fields)
        self.heads: dict[tuple[Any, ...], bytes] = {}
        self.layouts: dict[bytes, _Layout] = {}
        # Plain fields that change from message to message (a command id, a reading) would make every
        # header new: then only the fields' JSON is written or parsed and checked, and the rest of the
        # header, which describes the arrays, comes from these caches (keyed by the arrays' dtypes and
        # shapes when encoding, by the header's bytes from ',"arrays":' on when decoding).
        self.array_tails: dict[tuple[Any, ...], bytes] = {}
        self.shapes: dict[bytes, _Shape] = {}
        self.fields_start = pydantic_core.to_json(
            {"schema": cls.schema_name, "version": cls.schema_version, "fields": 0}
        )[:-2]
        self.write_fields = functools.partial(pydantic_core.to_json, inf_nan_mode="null")
        self.read_fields = functools.partial(pydantic_core.from_json, allow_inf_nan=False)
        self._fields_validator: Any = None
        self._compiled: Any = None

    def compiled(self) -> Any:
        """This type's compiled codec (``tactile_mw._fast.Codec``), made on first use; needs COMPILED."""
        if self._compiled is None:
            if COMPILED is None:
                raise RuntimeError("the compiled hot path is not loaded")
            self._compiled = COMPILED.Codec(
                self.cls, self, tuple(self.plain), tuple(self.array_names), self.field_names
            )
        return self._compiled

    def forget(self) -> None:
        """Drop every remembered header, here and in the compiled codec: the next frames take the full
        path (tests of the caches; nothing else needs it)."""
        self.heads.clear()
        self.layouts.clear()
        self.array_tails.clear()
        self.shapes.clear()
        if self._compiled is not None:
            self._compiled.forget()

    @classmethod
    def of(cls, msg_type: type[Message]) -> _Codec:
        arrays: dict[str, Array] = {}
        extra_constraints = False
        for name, info in msg_type.model_fields.items():
            specs = [meta for meta in info.metadata if isinstance(meta, Array)]
            if specs:
                arrays[name] = specs[0]
                extra_constraints |= len(info.metadata) > 1
        decorators = msg_type.__pydantic_decorators__
        direct = not (
            extra_constraints
            or decorators.validators
            or decorators.field_validators
            or decorators.root_validators
            or decorators.model_validators
            or msg_type.__pydantic_post_init__
            or msg_type.__private_attributes__
            or msg_type.model_config.get("extra") == "allow"
        )
        plain = [
            name for name in msg_type.model_fields if name not in arrays and name not in ("seq", "stamp")
        ]
        return cls(msg_type, arrays, plain, direct)

    # ------------------------------------------------------------------------------------------ encode

    def encode(self, msg: Message, seq: int, stamp: float, source: int = 0) -> bytes:
        arrays, key = self._key(msg)
        head = self.heads.get(key) if key is not None else None
        if head is not None:
            blobs = [a.tobytes() for a in arrays]
        else:
            head, blobs = self._new_header(msg, arrays, key)
        return b"".join([_fixed(head, seq, stamp, source, self.cls.schema_name), head, *blobs])

    def head_of(self, msg: Message) -> bytes | None:
        """The header ``msg`` is sent with, if it may be reused for every message of the same plain values,
        array dtypes and shapes (kept in the cache); None when the message must take the full path."""
        arrays, key = self._key(msg)
        if key is None:
            return None
        head = self.heads.get(key)
        if head is None:
            head, _ = self._new_header(msg, arrays, key)
        return head if self.heads.get(key) is head else None

    def _key(self, msg: Message) -> tuple[list[np.ndarray], tuple[Any, ...] | None]:
        """The message's arrays, and its key in the header cache (None if it cannot have one)."""
        values = msg.__dict__
        arrays = [values[name] for name in self.array_names]
        key: tuple[Any, ...] | None = tuple([(a.dtype, a.shape) for a in arrays])
        if self.plain:
            plain = tuple([values[name] for name in self.plain])
            types = tuple(map(type, plain))
            # Types are part of the key: True == 1 == 1.0, but each is written differently.
            key = (plain, types, key) if _PLAIN_TYPES.issuperset(types) else None
        return arrays, key

    def _new_header(
        self, msg: Message, arrays: list[np.ndarray], key: tuple[Any, ...] | None
    ) -> tuple[bytes, list[bytes]]:
        """The header of a layout not seen yet, kept for next time when it can be; ``key`` is None when
        plain fields hold more than JSON scalars."""
        values = msg.__dict__
        if key is not None:
            fields = {name: values[name] for name in self.plain}
            tail = self.array_tails.get(key[2]) if self.plain else None
            if tail is not None:
                head = self._varying_head(fields, tail)
                if head is not None:
                    self._keep_head(key, head)
                    return head, [a.tobytes() for a in arrays]
        else:
            fields = msg.model_dump(mode="json", exclude={"seq", "stamp", *self.array_names})
        checked = {}
        for name, value in zip(self.array_names, arrays, strict=True):
            spec = self.arrays[name]
            if value.dtype != spec.np_dtype:
                key = None  # converted here, so the key's dtype is not what the header says
            checked[name] = value if key is not None else spec.check(value, name)
        head, blobs = _header_json(self.cls.schema_name, self.cls.schema_version, fields, checked)
        if key is not None:
            self._keep_head(key, head)
        if key is not None and self.plain:
            # What follows the fields is the same for every message of these array dtypes and shapes.
            fields_end = len(self.fields_start) + len(_json_or_empty(fields))
            if head.startswith(self.fields_start) and head[fields_end:].startswith(_ARRAYS_AT):
                _bounded(self.array_tails)[key[2]] = head[fields_end:]
        return head, blobs

    def _keep_head(self, key: tuple[Any, ...], head: bytes) -> None:
        if len(head) <= _CACHE_HEAD_BYTES:
            _bounded(self.heads)[key] = head

    def _varying_head(self, fields: dict[str, Any], tail: bytes) -> bytes | None:
        """The header of ``fields`` before the array tail; None if the fields cannot be written (the full
        path then says why)."""
        try:
            return self.fields_start + self.write_fields(fields) + tail
        except (TypeError, ValueError, pydantic_core.PydanticSerializationError):
            return None

    # ------------------------------------------------------------------------------------------ decode

    def decode(self, data: bytes) -> Any:
        size = len(data)
        if size >= _PREFIX and data.startswith(MAGIC):
            # The common case first, with the fewest calls: a known header on a whole frame.
            head_len, seq, stamp = _SEQ_STAMP.unpack_from(data, 4)
            body_start = _PREFIX + head_len
            layout = self.layouts.get(data[_PREFIX:body_start])
            # The exact size the layout declares only: a padded or cut frame goes the full path, to say why.
            if layout is not None and body_start + layout.end == size and math.isfinite(stamp):
                values = layout.fields.copy()
                values["seq"] = seq
                values["stamp"] = stamp
                for name, dtype, shape, offset, finite in layout.arrays:
                    arr = np.ndarray(shape, dtype, data, body_start + offset)
                    if finite and arr.size and not np.isfinite(arr).all():
                        raise DecodeError("invalid", f"{name}: field {name!r} holds NaN or infinity")
                    values[name] = arr
                return self._instance(values)
            if layout is None and self.shapes and body_start <= size and math.isfinite(stamp):
                msg = self._decode_varying(data, body_start, seq, stamp)
                if msg is not None:
                    return msg
        body_start, seq, stamp = _prefix(data)
        return self._decode_full(data, body_start, data[_PREFIX:body_start], seq, stamp)

    def _decode_varying(self, data: bytes, body_start: int, seq: int, stamp: float) -> Any:
        """A frame whose arrays lie as in a header seen before and whose plain fields are new: parse and
        check the fields alone. None when anything differs from that (the full path then decides, and
        words any error)."""
        head = data[_PREFIX:body_start]
        cut = head.rfind(_ARRAYS_AT)
        start = len(self.fields_start)
        if cut <= start or not head.startswith(self.fields_start):
            return None
        shape = self.shapes.get(head[cut:])
        if shape is None or body_start + shape.end != len(data):
            return None
        validator = self.fields_validator()
        if validator is None:
            return None
        try:
            parsed = self.read_fields(head[start:cut])
            if type(parsed) is not dict:
                return None
            checked = validator.validate_python(parsed)
        except ValueError:  # not JSON, or a ValidationError
            return None
        values = dict.fromkeys(self.field_names)
        values.update(checked.__dict__)
        values["seq"] = seq
        values["stamp"] = stamp
        for name, dtype, dims, offset, finite in shape.arrays:
            arr = np.ndarray(dims, dtype, data, body_start + offset)
            if finite and arr.size and not np.isfinite(arr).all():
                return None
            values[name] = arr
        return self._instance(values)

    def _instance(self, values: dict[str, Any]) -> Any:
        """A message of this type holding ``values`` (every field, each checked already), as pydantic's
        validator leaves one."""
        msg = self.cls.__new__(self.cls)
        _object_setattr(msg, "__dict__", values)
        _object_setattr(msg, "__pydantic_fields_set__", set(self.field_names))
        _object_setattr(msg, "__pydantic_extra__", None)
        _object_setattr(msg, "__pydantic_private__", None)
        return msg

    def fields_validator(self) -> Any:
        """The validator of a model of the plain fields alone, with the message type's own definitions
        and configuration: each plain field is checked as the whole message's validation would check it.
        None for a type whose validation may see more than one field at a time (``direct`` is false)."""
        if not (self.direct and self.plain):
            return None
        if self._fields_validator is None:
            definitions: dict[str, Any] = {
                name: (self.cls.model_fields[name].annotation, self.cls.model_fields[name])
                for name in self.plain
            }
            fields_model = create_model(
                f"{self.cls.__name__}Fields", __config__=self.cls.model_config, **definitions
            )
            self._fields_validator = fields_model.__pydantic_validator__
        return self._fields_validator

    def _decode_full(self, data: bytes, body_start: int, head: bytes, seq: int, stamp: float) -> Any:
        schema, version, fields, array_meta = _header_parts(_header(data, body_start))
        arrays = _decode_arrays(array_meta, data, body_start)
        msg = _bind(self.cls, schema, version, seq, stamp, fields, arrays)
        if self.direct and len(head) <= _CACHE_HEAD_BYTES:
            self._remember(head, msg, array_meta)
        return msg

    def _remember(self, head: bytes, msg: Message, array_meta: dict[str, Any]) -> None:
        values = msg.__dict__
        plain = {name: values[name] for name in self.plain}
        arrays = []
        end = 0
        for name in self.array_names:
            meta = array_meta[name]
            arr = values[name]
            spec = self.arrays[name]
            if arr.dtype != _dtype(meta["dtype"]):
                return  # validation converted it: not a plain view of the bytes
            finite = not spec.allow_nonfinite and arr.dtype.kind in "fc"
            arrays.append((name, arr.dtype, arr.shape, int(meta["offset"]), finite))
            end = max(end, int(meta["offset"]) + int(meta["nbytes"]))
        cut = head.rfind(_ARRAYS_AT)
        if self.plain and cut > len(self.fields_start) and head.startswith(self.fields_start):
            _bounded(self.shapes)[head[cut:]] = _Shape(tuple(arrays), end)
        if not _PLAIN_TYPES.issuperset(map(type, plain.values())):
            return  # mutable values cannot be shared between messages
        # In field order, with placeholders, so a copy has the order a validated message has.
        fields = {name: plain.get(name) for name in self.field_names}
        _bounded(self.layouts)[head] = _Layout(fields, tuple(arrays), end)


def from_jsonable(cls: type[M], data: Mapping[str, Any]) -> M:
    """Build a message from JSON-like data (``tmw pub --json``); raises :class:`MessageError`."""
    try:
        return cls.model_validate(dict(data))
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or 'message'}: {e['msg']}" for e in exc.errors()
        )
        raise MessageError(f"not a valid {cls.schema_name}: {problems}") from None


def now() -> float:
    return time.time()
