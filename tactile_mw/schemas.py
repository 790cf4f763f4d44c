"""JSON Schemas and JSON forms of samples that Foxglove and Lichtblick read, plot and decode.

A recording (``tmw record``) and the live bridge (``tmw foxglove``) give every port a ``json`` channel with
a ``jsonschema`` schema. Foxglove's JSON Schema parser (Foxglove Studio's and Lichtblick's
``parseJsonSchema``) accepts only a small part of JSON Schema, so the schema pydantic writes is turned into
that part here, and every sample is written in exactly the shape its schema states:

- every property has a ``type`` (``Optional[X]`` becomes X: a missing value is ``null`` in the message);
- ``$ref`` is written out in place, ``Literal`` and ``enum`` keep their ``type``;
- an array's ``items`` is a scalar or an object, never an array, which the parser refuses: a numpy array
  of fixed rank 2 or more is written as rows, each an object whose ``values`` holds the next axis, so
  taxel 3, sample 10 of a ``(12, 100)`` array is the plottable path ``taxels[3].values[10]``; a 1-D array
  is a plain list (``angle_marginal[5]``); an array of any rank is written flat, in C order;
- a field the parser cannot describe (``Any``, ``dict[str, X]``, lists of lists, unions of types) is
  written as a JSON text string (``_tmw.json_fields`` names them);
- non-finite floats, which JSON cannot hold, are written as ``null``; ``_tmw.arrays.<name>.nonfinite``
  says where they were, so replay rebuilds the exact frame.

``_tmw`` (schema, version, each array's dtype and shape) is described property by property too.
:func:`foxglove_problems` checks a schema against the parser's rules; the tests run it, and the real
parser, over every registered message type.
"""

from __future__ import annotations

import copy
import functools
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from mcap.decoder import DecoderFactory

from tactile_mw.errors import DataError, RegistryError
from tactile_mw.messages import Frame, Message, message_type

#: The key of the object that holds one row of an array of rank 2 or more.
ROW_KEY = "values"
META_KEY = "_tmw"
_SCALAR_TYPES = ("boolean", "integer", "number", "string")
_ITEM_TYPES = (*_SCALAR_TYPES, "object")
_NULL = {"type": "null"}


# ------------------------------------------------------------------------------------------ the plan


@dataclass(frozen=True)
class ArrayForm:
    """How one array field is written: ``rank`` nested levels (1 is a flat list) of ``item`` scalars."""

    rank: int
    item: str  # "boolean", "integer" or "number"


@dataclass(frozen=True)
class JsonPlan:
    """The Foxglove-valid schema of one message type and how its samples are written to match it."""

    schema_name: str
    version: int
    schema: dict[str, Any]
    arrays: dict[str, ArrayForm] = field(default_factory=dict)
    json_fields: frozenset[str] = frozenset()

    @property
    def schema_bytes(self) -> bytes:
        return json.dumps(self.schema, allow_nan=False).encode()


def _item_type(dtype: np.dtype[Any] | str) -> str:
    kind = np.dtype(dtype).kind
    if kind == "b":
        return "boolean"
    if kind in "iu":
        return "integer"
    return "number"  # floats; complex numbers go as interleaved real and imaginary parts


def _array_schema(form: ArrayForm, description: str | None) -> dict[str, Any]:
    schema: dict[str, Any] = {"type": "array", "items": {"type": form.item}}
    for _ in range(form.rank - 1):
        schema = {"type": "array", "items": {"type": "object", "properties": {ROW_KEY: schema}}}
    if description:
        schema["description"] = description
    return schema


def _meta_schema(array_names: list[str]) -> dict[str, Any]:
    array_meta = {
        "type": "object",
        "properties": {
            "dtype": {"type": "string", "description": "numpy dtype, e.g. |u1 or <f8"},
            "shape": {"type": "array", "items": {"type": "integer"}},
            "nonfinite": {"type": "string", "description": "JSON: flat indices of NaN and infinities"},
        },
    }
    return {
        "type": "object",
        "description": "tactile-mw frame metadata: what replay needs to rebuild the exact frame",
        "properties": {
            "schema": {"type": "string"},
            "version": {"type": "integer"},
            "arrays": {
                "type": "object",
                "properties": {name: copy.deepcopy(array_meta) for name in array_names},
            },
            "json_fields": {
                "type": "array",
                "items": {"type": "string"},
                "description": "fields written as JSON text",
            },
        },
    }


def _json_text_schema(original: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {"type": "string", "contentMediaType": "application/json"}
    text = original.get("description")
    out["description"] = f"{text} (as JSON text)" if text else "a JSON value, as JSON text"
    return out


class _Unrepresentable(Exception):
    """A part of a schema that Foxglove's parser cannot describe: the field goes as JSON text."""


def _resolve(schema: Mapping[str, Any], defs: Mapping[str, Any], depth: int = 0) -> dict[str, Any]:
    """``schema`` with every ``$ref`` written out and every part reduced to what the parser reads."""
    if depth > 32:
        raise _Unrepresentable("recursive type")
    out = dict(schema)
    ref = out.pop("$ref", None)
    if ref is not None:
        target = defs.get(str(ref).rsplit("/", 1)[-1])
        if target is None:
            raise _Unrepresentable(f"unresolved {ref}")
        out = {**target, **out}
    for keyword in ("anyOf", "oneOf"):
        alternatives = out.pop(keyword, None)
        if alternatives is None:
            continue
        out, finished = _resolve_union(out, keyword, alternatives, defs, depth)
        if finished:
            return out
    kind = _single_type(out)
    if kind == "object":
        properties = out.get("properties")
        if not isinstance(properties, dict) or not properties:
            raise _Unrepresentable("an object without fixed properties")
        out["properties"] = {k: _resolve(v, defs, depth + 1) for k, v in properties.items()}
        out.pop("additionalProperties", None)
    elif kind == "array":
        out["items"] = _resolve_items(out, defs, depth)
    elif kind not in _SCALAR_TYPES:
        raise _Unrepresentable(f"type {kind!r}")
    if out.get("contentEncoding") not in (None, "base64") or (kind != "string" and "contentEncoding" in out):
        raise _Unrepresentable("content encoding")
    return out


def _resolve_union(
    out: dict[str, Any], keyword: str, alternatives: list[Any], defs: Mapping[str, Any], depth: int
) -> tuple[dict[str, Any], bool]:
    """An ``anyOf``/``oneOf`` folded into ``out``; True when ``out`` is final (the parser's enum form)."""
    kept = [a for a in alternatives if a != _NULL]
    if len(kept) < len(alternatives):
        text = out.get("description")
        out["description"] = f"{text} (null when not set)" if text else "null when not set"
    if keyword == "oneOf" and all(isinstance(a.get("const"), (int, float)) for a in kept):
        out[keyword] = kept  # the parser's enum form: number constants with titles
        return out, True
    resolved = [_resolve(a, defs, depth + 1) for a in kept]
    if not resolved:
        raise _Unrepresentable("only null")
    if len({json.dumps(r, sort_keys=True) for r in resolved}) == 1:
        return {**resolved[0], **out}, False
    if {r.get("type") for r in resolved} <= {"integer", "number"}:
        return {"type": "number", **out}, False
    raise _Unrepresentable("a union of types")


def _single_type(out: dict[str, Any]) -> Any:
    """The one JSON type of ``out`` (null dropped, inferred from ``enum`` or ``const``), set in ``out``."""
    kind = out.get("type")
    if isinstance(kind, list):
        kinds = [k for k in kind if k != "null"]
        if len(kinds) != 1:
            raise _Unrepresentable("several types")
        out["type"] = kind = kinds[0]
    if kind is None:
        if "enum" in out:
            out["type"] = kind = _type_of_values(out["enum"])
        elif "const" in out:
            out["type"] = kind = _type_of_values([out["const"]])
        else:
            raise _Unrepresentable("no type")
    return kind


def _resolve_items(out: dict[str, Any], defs: Mapping[str, Any], depth: int) -> dict[str, Any]:
    """An array's one item type, resolved; arrays of arrays and tuples cannot be described."""
    items = out.get("items")
    if "prefixItems" in out or not isinstance(items, dict):
        raise _Unrepresentable("an array without one item type")
    items = _resolve(items, defs, depth + 1)
    if items.get("type") not in _ITEM_TYPES:
        raise _Unrepresentable("an array of arrays")
    return items


def _type_of_values(values: list[Any]) -> str:
    kinds = {_type_of_value(v) for v in values if v is not None}
    if kinds <= {"integer", "number"} and kinds:
        return "number" if "number" in kinds else "integer"
    if len(kinds) == 1:
        return kinds.pop()
    raise _Unrepresentable("values of several types")


def _type_of_value(value: Any) -> str:
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "number"
    if isinstance(value, str):
        return "string"
    raise _Unrepresentable(type(value).__name__)


@functools.cache
def plan_for_type(cls: type[Message]) -> JsonPlan:
    """The Foxglove-valid schema of a registered message type."""
    raw = cls.model_json_schema()
    defs = raw.get("$defs", {})
    properties: dict[str, Any] = {}
    arrays: dict[str, ArrayForm] = {}
    json_fields: set[str] = set()
    array_specs = cls._array_fields
    for name, prop in raw.get("properties", {}).items():
        spec = array_specs.get(name)
        if spec is not None:
            rank = 1 if spec.shape is None else max(1, len(spec.shape))
            arrays[name] = ArrayForm(rank, _item_type(spec.np_dtype))
            properties[name] = _array_schema(arrays[name], prop.get("description"))
            continue
        try:
            properties[name] = _resolve(prop, defs)
        except _Unrepresentable:
            json_fields.add(name)
            properties[name] = _json_text_schema(prop)
    return _finish(cls.schema_name, cls.schema_version, raw, properties, arrays, json_fields)


def plan_for_frame(frame: Frame) -> JsonPlan:
    """The schema of the frame's registered type, or, for a type unknown here, one the sample shows."""
    try:
        cls = message_type(frame.schema)
    except RegistryError:
        cls = None
    if cls is not None and cls.schema_version == frame.version:
        return plan_for_type(cls)
    properties: dict[str, Any] = {"seq": {"type": "integer"}, "stamp": {"type": "number"}}
    json_fields: set[str] = set()
    for name, value in frame.fields.items():
        try:
            properties[name] = _schema_of_value(value)
        except _Unrepresentable:
            json_fields.add(name)
            properties[name] = _json_text_schema({})
    arrays = {name: ArrayForm(1, _item_type(arr.dtype)) for name, arr in frame.arrays.items()}
    for name, form in arrays.items():
        properties[name] = _array_schema(form, "flat, in C order; _tmw.arrays gives the shape")
    raw = {"title": frame.schema, "description": f"{frame.schema} as its first sample showed it"}
    return _finish(frame.schema, frame.version, raw, properties, arrays, json_fields)


def _schema_of_value(value: Any) -> dict[str, Any]:
    if value is None:
        raise _Unrepresentable("null")
    if isinstance(value, list):
        if not value:
            raise _Unrepresentable("an empty list")
        return {"type": "array", "items": _schema_of_value(value[0]) | {"type": _type_of_values(value)}}
    if isinstance(value, dict):
        raise _Unrepresentable("an object")
    return {"type": _type_of_value(value)}


def _finish(
    name: str,
    version: int,
    raw: Mapping[str, Any],
    properties: dict[str, Any],
    arrays: dict[str, ArrayForm],
    json_fields: set[str],
) -> JsonPlan:
    properties[META_KEY] = _meta_schema(list(arrays))
    schema: dict[str, Any] = {"$schema": "https://json-schema.org/draft/2020-12/schema"}
    for key in ("title", "description"):
        if key in raw:
            schema[key] = raw[key]
    schema["type"] = "object"
    schema["properties"] = properties
    return JsonPlan(name, version, schema, arrays, frozenset(json_fields))


# ------------------------------------------------------------------------------------------ messages


def _rows(values: Any, rank: int) -> Any:
    if rank <= 1:
        return values
    return [{ROW_KEY: _rows(row, rank - 1)} for row in values]


def _unrows(value: Any) -> Any:
    if isinstance(value, list) and value and isinstance(value[0], dict):
        return [_unrows(row[ROW_KEY]) for row in value]
    return value


def _array_json(arr: np.ndarray, form: ArrayForm | None) -> tuple[Any, dict[str, Any]]:
    meta: dict[str, Any] = {"dtype": arr.dtype.str, "shape": list(arr.shape)}
    data = arr
    if data.dtype.kind == "c":
        data = np.ascontiguousarray(data).view(data.real.dtype)
    rank = form.rank if form is not None and form.rank == arr.ndim else 1
    if data.dtype.kind == "f" and data.size and not np.isfinite(data).all():
        flat = data.ravel()
        where = {
            "nan": np.flatnonzero(np.isnan(flat)).tolist(),
            "inf": np.flatnonzero(flat == np.inf).tolist(),
            "-inf": np.flatnonzero(flat == -np.inf).tolist(),
        }
        meta["nonfinite"] = json.dumps({k: v for k, v in where.items() if v})
        values: list[Any] = [None if not math.isfinite(x) else x for x in flat.tolist()]
        if rank > 1:
            values = np.asarray(values, dtype=object).reshape(data.shape).tolist()
    else:
        values = data.ravel().tolist() if rank == 1 else data.tolist()
    return _rows(values, rank), meta


def message_json(frame: Frame, plan: JsonPlan) -> dict[str, Any]:
    """The sample as the JSON object its plan's schema describes."""
    body: dict[str, Any] = {"seq": frame.seq, "stamp": frame.stamp}
    for name, value in frame.fields.items():
        body[name] = json.dumps(value, allow_nan=False) if name in plan.json_fields else value
    arrays: dict[str, Any] = {}
    for name, arr in frame.arrays.items():
        body[name], arrays[name] = _array_json(arr, plan.arrays.get(name))
    meta: dict[str, Any] = {"schema": frame.schema, "version": frame.version, "arrays": arrays}
    if plan.json_fields:
        meta["json_fields"] = sorted(plan.json_fields & frame.fields.keys())
    body[META_KEY] = meta
    return body


def message_bytes(frame: Frame, plan: JsonPlan) -> bytes:
    return json.dumps(message_json(frame, plan), separators=(",", ":"), allow_nan=False).encode()


def frame_from_message(body: dict[str, Any]) -> Frame:
    """Rebuild the frame of :func:`message_json` (and of recordings made before it: nested lists)."""
    try:
        meta = body.pop(META_KEY)
        arrays = {}
        for name, spec in meta["arrays"].items():
            dtype = np.dtype(spec["dtype"])
            values = _unrows(body.pop(name))
            store = np.zeros(0, dtype).real.dtype  # complex numbers: pairs of floats
            nonfinite = json.loads(spec["nonfinite"]) if spec.get("nonfinite") else {}
            if nonfinite:
                flat = np.asarray(values, dtype=object).ravel()
                for label, number in (("nan", math.nan), ("inf", math.inf), ("-inf", -math.inf)):
                    flat[nonfinite.get(label, [])] = number
                values = flat.tolist()
            arr = np.asarray(values, dtype=store)
            if dtype.kind == "c":
                arr = np.ascontiguousarray(arr).ravel().view(dtype)
            arrays[name] = arr.reshape(spec["shape"])
        for name in meta.get("json_fields", []):
            body[name] = json.loads(body[name])
        seq = int(body.pop("seq"))
        stamp = float(body.pop("stamp"))
        return Frame(str(meta["schema"]), int(meta["version"]), seq, stamp, body, arrays)
    except (ValueError, KeyError, TypeError, AttributeError, IndexError) as exc:
        raise DataError(f"a recorded message is not a tactile-mw sample: {exc}") from None


# ------------------------------------------------------------------------------------------ the rules


def foxglove_problems(schema: Mapping[str, Any], where: str = "") -> list[str]:
    """What Foxglove's JSON Schema parser would refuse in ``schema`` (an object schema), one line each.

    The parser's rules: an object has ``"type": "object"`` and ``properties``; every property has a
    ``type`` (or is a ``oneOf`` of number constants); an array has ``items`` whose ``type`` is a scalar or
    an object (not an array); a string's ``contentEncoding`` is absent or ``base64``; no ``null`` type.
    """
    here = where or "schema"
    problems: list[str] = []
    if schema.get("type") != "object":
        return [f"{here}: type is {schema.get('type')!r}, not 'object'"]
    properties = schema.get("properties")
    if not isinstance(properties, Mapping):
        return [f"{here}: an object without properties"]
    for name, prop in properties.items():
        problems += _property_problems(prop, f"{where}.{name}" if where else name)
    return problems


def _property_problems(prop: Any, path: str) -> list[str]:
    if not isinstance(prop, Mapping):
        return [f"{path}: not a schema"]
    if isinstance(prop.get("oneOf"), list):
        ok = all(isinstance(a, Mapping) and isinstance(a.get("const"), (int, float)) for a in prop["oneOf"])
        return [] if ok else [f"{path}: oneOf alternatives must be number constants"]
    kind = prop.get("type")
    if kind == "object":
        return foxglove_problems(prop, path)
    if kind == "array":
        items = prop.get("items")
        if not isinstance(items, Mapping):
            return [f"{path}: an array without items"]
        item_kind = items.get("type")
        if item_kind == "object":
            return foxglove_problems(items, f"{path}[]")
        if item_kind not in _SCALAR_TYPES:
            return [f"{path}[]: array items of type {item_kind!r} (scalars or objects only)"]
        if items.get("contentEncoding") is not None:
            return [f"{path}[]: array items with a contentEncoding"]
        return []
    if kind == "string":
        encoding = prop.get("contentEncoding")
        return [] if encoding in (None, "base64") else [f"{path}: contentEncoding {encoding!r}"]
    if kind in ("boolean", "integer", "number"):
        return []
    return [f"{path}: type {kind!r} (needs one of boolean, integer, number, string, object, array)"]


# ------------------------------------------------------------------------------------------ decoding


class JsonDecoderFactory:
    """A ``mcap`` decoder factory for the ``json`` channels of a recording: each message as a dict.
    :func:`decoder_factory` joins it with the protobuf one, for the heat maps."""

    def decoder_for(self, message_encoding: str, schema: Any) -> Callable[[bytes], Any] | None:
        if message_encoding != "json":
            return None
        return json.loads


def decoder_factory() -> DecoderFactory:
    """A decoder factory for every channel a tactile-mw recording holds (``json`` and ``protobuf``)."""
    from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory

    json_factory = JsonDecoderFactory()
    protobuf_factory = ProtobufDecoderFactory()

    class RecordingDecoderFactory(DecoderFactory):
        def decoder_for(self, message_encoding: str, schema: Any) -> Callable[[bytes], Any] | None:
            return json_factory.decoder_for(message_encoding, schema) or protobuf_factory.decoder_for(
                message_encoding, schema
            )

    return RecordingDecoderFactory()
