"""Loading configs: YAML files, ``--set a.b=value`` overrides, and validation that names the field."""

from __future__ import annotations

import copy
import difflib
import types
import typing
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ValidationError

from tactile_mw.errors import ConfigError

ModelT = TypeVar("ModelT", bound=BaseModel)


def read_yaml(path: str | Path) -> dict[str, Any]:
    """A YAML file holding a mapping; an empty file is an empty mapping."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"cannot read config {path}: {exc.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path} is not valid YAML: {exc}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path} must hold a mapping of settings, not a {type(data).__name__}")
    return data


def parse_override(text: str) -> tuple[list[str], Any]:
    """``"a.b=3"`` -> (["a", "b"], 3). The value is read as YAML, so ``true``, ``[1, 2]`` and ``x`` work."""
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"override {text!r} must look like key.sub=value")
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError:
        value = raw
    return [part for part in key.strip().split(".")], value


def apply_overrides(data: Mapping[str, Any], overrides: Iterable[str]) -> dict[str, Any]:
    """A deep copy of ``data`` with each ``key.path=value`` set."""
    result: dict[str, Any] = copy.deepcopy(dict(data))
    for text in overrides:
        path, value = parse_override(text)
        node = result
        for part in path[:-1]:
            child = node.get(part)
            if child is None:
                child = node[part] = {}
            elif not isinstance(child, dict):
                raise ConfigError(f"override {text!r}: {part!r} is a value, not a section")
            node = child
        node[path[-1]] = value
    return result


def format_validation_error(exc: ValidationError, where: str, model: type[BaseModel] | None = None) -> str:
    """One line naming each bad field by its full path; with ``model``, an unknown setting gets the close
    matches among the settings that model allows at that place (``did you mean 'max_steps'?``)."""
    lines = []
    for error in exc.errors():
        loc = ".".join(str(p) for p in error["loc"])
        field = f"{where}.{loc}" if where and loc else (loc or where)
        if error["type"] == "extra_forbidden":
            known = known_settings(model, error["loc"][:-1]) if model is not None else []
            lines.append(f"{field}: unknown setting{did_you_mean(str(error['loc'][-1]), known)}")
        elif error["type"] == "value_error" and "error" in error.get("ctx", {}):
            # A validator's own message (a backend's, a registry's) as it wrote it, without pydantic's prefix.
            lines.append(f"{field}: {str(error['ctx']['error']).removeprefix('invalid config: ')}")
        else:
            lines.append(f"{field}: {error['msg']}")
    return "invalid config: " + "; ".join(lines)


def did_you_mean(name: str, known: Iterable[str]) -> str:
    """``"; did you mean 'x'?"`` for the closest of ``known``, or a hint to check the spelling."""
    close = difflib.get_close_matches(name, list(known), n=1, cutoff=0.6)
    if close:
        return f"; did you mean {close[0]!r}?"
    known = sorted(known)
    if known:
        return f" (known: {', '.join(known)})"
    return " (check its spelling)"


def known_settings(model: type[BaseModel] | None, loc: tuple[int | str, ...]) -> list[str]:
    """The field names of the model found at ``loc`` inside ``model`` (nested models, lists, dicts)."""
    annotation: Any = model
    for part in loc:
        annotation = _model_in(annotation)
        if annotation is None:
            return []
        if isinstance(annotation, type) and issubclass(annotation, BaseModel):
            info = annotation.model_fields.get(str(part))
            if info is None:
                return []
            annotation = info.annotation
        else:  # a list or dict of models: the index or key leads to the item type
            annotation = annotation[1]
    found = _model_in(annotation)
    if isinstance(found, type) and issubclass(found, BaseModel):
        return list(found.model_fields)
    return []


def _model_in(annotation: Any) -> Any:
    """The model an annotation holds: itself, ``Model | None``, or ("item", Model) for list/dict items."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin in (typing.Union, types.UnionType):
        for arg in args:
            found = _model_in(arg)
            if found is not None:
                return found
        return None
    if origin in (list, tuple, set, frozenset) and args:
        return ("item", args[0])
    if origin in (dict, Mapping) and len(args) == 2:
        return ("item", args[1])
    return None


def validate_model(model: type[ModelT], data: Mapping[str, Any], where: str = "") -> ModelT:
    """Validate ``data`` into ``model``; a failure is a :class:`ConfigError` naming each bad field."""
    try:
        return model.model_validate(dict(data))
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, where, model)) from None


def load_config(
    model: type[ModelT],
    path: str | Path | None = None,
    overrides: Iterable[str] = (),
    base: Mapping[str, Any] | None = None,
) -> ModelT:
    """File, then ``base`` merged over it, then overrides; validated into ``model``."""
    data: dict[str, Any] = read_yaml(path) if path is not None else {}
    if base:
        data = _deep_merge(data, base)
    return validate_model(model, apply_overrides(data, overrides))


def _deep_merge(low: Mapping[str, Any], high: Mapping[str, Any]) -> dict[str, Any]:
    merged = copy.deepcopy(dict(low))
    for key, value in high.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            merged[key] = _deep_merge(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged
