"""Strict YAML -> dataclass loading.

Every config in Doorstep is a (frozen) dataclass; YAML is only read at the edge, here. The loader
rejects unknown keys, missing required keys and mistyped values, and names the file and the dotted
field in the message: ``missions/D1.yaml: geofence.alt_max_m: expected a number, got 'high'``.
Dataclasses may add cross-field checks in a ``validate(self) -> None`` method that raises
``ConfigError`` with a field path relative to the dataclass; the loader prefixes file and parent path.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")


class ConfigError(ValueError):
    """A config value is missing, unknown, mistyped or impossible.

    ``field`` is the dotted path inside the file (``geofence.alt_max_m``); ``source`` the file name.
    """

    def __init__(self, field: str, message: str, source: str | None = None):
        self.field = field
        self.reason = message
        self.source = source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{field}: {message}" if field else f"{where}{message}")


def _describe(value: Any) -> str:
    return f"{value!r} ({type(value).__name__})"


def _convert(value: Any, hint: Any, path: str) -> Any:
    """Convert a YAML value to the annotated type, or raise ConfigError naming ``path``."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        if len(inner) == 1:
            return _convert(value, inner[0], path)
        errors = []
        for arg in inner:
            try:
                return _convert(value, arg, path)
            except ConfigError as err:
                errors.append(err.reason)
        raise ConfigError(path, " or ".join(errors))
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(path, f"expected one of {', '.join(map(repr, args))}, got {_describe(value)}")
        return value
    if origin in (tuple,):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(path, f"expected a list, got {_describe(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{path}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(path, f"expected a list of {len(args)} values, got {len(value)}")
        return tuple(_convert(v, a, f"{path}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if origin in (list,):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(path, f"expected a list, got {_describe(value)}")
        return [_convert(v, args[0], f"{path}[{i}]") for i, v in enumerate(value)]
    if dataclasses.is_dataclass(hint):
        return from_dict(hint, value, path)
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(path, f"expected true or false, got {_describe(value)}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(path, f"expected an integer, got {_describe(value)}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(path, f"expected a number, got {_describe(value)}")
        if not math.isfinite(value):
            raise ConfigError(path, f"expected a finite number, got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(path, f"expected a string, got {_describe(value)}")
        return value
    if hint is Any:
        return value
    raise TypeError(f"config type {hint!r} at {path} is not supported by the loader")


def from_dict(cls: type[T], data: Any, path: str = "") -> T:
    """Build dataclass ``cls`` from a mapping, strictly. ``path`` prefixes field names in errors."""
    prefix = f"{path}." if path else ""
    if not isinstance(data, dict):
        raise ConfigError(path, f"expected a mapping of {cls.__name__} fields, got {_describe(data)}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(map(str, data)) - set(fields))
    if unknown:
        raise ConfigError(
            f"{prefix}{unknown[0]}", f"unknown key (expected one of: {', '.join(sorted(fields))})"
        )
    kwargs = {}
    for name, f in fields.items():
        if name in data:
            kwargs[name] = _convert(data[name], hints[name], f"{prefix}{name}")
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{prefix}{name}", "required key is missing")
    try:
        obj = cls(**kwargs)  # a dataclass may validate itself on construction (``__post_init__``)
        validate = getattr(obj, "validate", None)
        if validate is not None:
            validate()
    except ConfigError as err:
        field = f"{prefix}{err.field}" if err.field else path
        raise ConfigError(field, err.reason) from None
    return obj


def load_yaml(cls: type[T], file: str | Path, error: type[ConfigError] = ConfigError, prepare=None) -> T:
    """Read ``file`` and build ``cls``; every problem raises ``error`` naming the file and field. ``prepare``,
    if given, turns the file's data into what is built (a default that depends on other fields; it may raise
    ConfigError too)."""
    source = str(file)
    try:
        text = Path(file).read_text()
    except OSError as err:
        raise error("", f"cannot read the file ({err.strerror})", source) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise error("", f"not valid YAML: {err}", source) from None
    try:
        data = data if data is not None else {}
        return from_dict(cls, prepare(data) if prepare is not None else data)
    except ConfigError as err:
        raise error(err.field, err.reason, source) from None


def to_dict(obj: Any) -> Any:
    """Dataclass -> plain YAML-able data (tuples become lists)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    return obj
