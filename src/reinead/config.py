"""Typed configuration: nested dataclasses read from YAML, with `section.field=value` overrides.

A YAML file holds any subset of a `RunConfig`'s sections (world, dynamics, backbone, oapa,
defender, offline, online, attacks, test_limit, seed) on top of a preset; unknown keys are
refused by name, and values are converted to the field's type (lists to tuples).
"""

from __future__ import annotations

import dataclasses
import json
import typing
from pathlib import Path
from typing import Any

import yaml

from reinead.errors import ConfigError


def _convert(kind: Any, value: Any, where: str) -> Any:
    if dataclasses.is_dataclass(kind) and isinstance(value, dict):
        return from_dict(kind, value, where)
    origin = typing.get_origin(kind)
    if origin is tuple and isinstance(value, list):
        return tuple(value)
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        options = [option for option in typing.get_args(kind) if option is not type(None)]
        if value is None or len(options) != 1:
            return value
        return _convert(options[0], value, where)
    if kind is float and isinstance(value, int):
        return float(value)
    return value


def from_dict(cls: type, data: dict, where: str = "config", base: Any = None) -> Any:
    """An instance of dataclass `cls` from a dict, on top of `base` (or the defaults)."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where} must be a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = {field.name for field in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(f"{where} has no field {', '.join(unknown)}; it has {', '.join(sorted(names))}")
    values = {}
    for name, value in data.items():
        current = getattr(base, name) if base is not None else None
        if dataclasses.is_dataclass(hints[name]):
            values[name] = from_dict(hints[name], value, f"{where}.{name}", current)
        else:
            values[name] = _convert(hints[name], value, f"{where}.{name}")
    try:
        return dataclasses.replace(base, **values) if base is not None else cls(**values)
    except TypeError as error:
        raise ConfigError(f"{where}: {error}") from error


def load_yaml(path: Path) -> dict:
    """The mapping in a YAML file, or a clear error."""
    if not path.is_file():
        raise ConfigError(f"config file {path} does not exist")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as error:
        raise ConfigError(f"config file {path} is not valid YAML: {error}") from error
    if not isinstance(data, dict):
        raise ConfigError(f"config file {path} must hold a mapping of sections")
    return data


def parse_assignment(assignment: str) -> tuple[str, Any]:
    """`key=value` as (key, value), the value parsed as JSON, else kept as text."""
    key, sign, text = assignment.partition("=")
    if not sign or not key:
        raise ConfigError(f"override {assignment!r} is not of the form key=value")
    try:
        return key, json.loads(text)
    except json.JSONDecodeError:
        return key, text


def apply_overrides(cls: type, base: Any, assignments: list[str]) -> Any:
    """Apply `section.field=value` assignments (`parse_assignment`)."""
    for assignment in assignments:
        key, value = parse_assignment(assignment)
        for part in reversed(key.split(".")):
            value = {part: value}
        base = from_dict(cls, value, "override", base)
    return base


def to_dict(config: Any) -> dict:
    """The config as plain data (for checkpoints and reports)."""
    return json.loads(json.dumps(dataclasses.asdict(config), default=str))
