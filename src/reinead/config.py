"""Typed configuration: nested dataclasses read from YAML, with `section.field=value` overrides.

A YAML file holds any subset of a config's sections (a `RunConfig`'s world, dynamics, backbone,
oapa, defender, offline, online, attacks, test_limit, seed, ...) on top of a preset; unknown keys
are refused by name, and values are converted to the field's type (lists to tuples). A list given
for a mapping field picks those entries of the mapping it goes on top of (`attacks: [mim, usp]`:
those two of the preset's attacks, at its budgets). The presets themselves are such files, shipped
in a `presets` folder beside the config they configure (`load_preset`).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import types
import typing
from pathlib import Path
from typing import Any

import yaml

from reinead.errors import ConfigError

TYPE_NAMES = {int: "an integer", float: "a number", str: "a string", bool: "true or false", dict: "a mapping"}


def _convert(kind: Any, value: Any, where: str) -> Any:
    """`value` as the field's type `kind` (lists to tuples, integers to floats), or a ConfigError
    that names the field and what it expects."""
    if dataclasses.is_dataclass(kind) and isinstance(value, dict):
        return from_dict(kind, value, where)
    origin = typing.get_origin(kind)
    if origin in (typing.Union, types.UnionType):
        options = [option for option in typing.get_args(kind) if option is not type(None)]
        if value is None and len(options) < len(typing.get_args(kind)):
            return None
        if len(options) != 1:
            return value
        return _convert(options[0], value, where)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where} must be a list, got {value!r}")
        args = typing.get_args(kind)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], item, f"{where}[{i}]") for i, item in enumerate(value))
        if args and len(args) != len(value):
            raise ConfigError(f"{where} must be a list of {len(args)} values, got {value!r}")
        return tuple(_convert(arg, item, f"{where}[{i}]") for i, (arg, item) in enumerate(zip(args, value,
                                                                                             strict=True)))
    if origin is dict:
        kind = dict
    if kind in TYPE_NAMES:
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            return float(value)
        if not isinstance(value, kind) or (kind is not bool and isinstance(value, bool)):
            raise ConfigError(f"{where} must be {TYPE_NAMES[kind]}, got {value!r}")
    return value


def from_dict(cls: type, data: dict, where: str = "config", base: Any = None) -> Any:
    """An instance of dataclass `cls` from a dict, on top of `base` (or the defaults)."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where or 'the config'} must be a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = {field.name for field in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(f"{where or 'the config'} has no field {', '.join(unknown)}; "
                          f"it has {', '.join(sorted(names))}")
    values = {}
    for name, value in data.items():
        current = getattr(base, name) if base is not None else None
        field_name = f"{where}.{name}" if where else name
        if dataclasses.is_dataclass(hints[name]):
            values[name] = from_dict(hints[name], value, field_name, current)
        elif isinstance(value, list) and isinstance(current, dict):
            values[name] = _pick(current, value, field_name)
        else:
            values[name] = _convert(hints[name], value, field_name)
    try:
        return dataclasses.replace(base, **values) if base is not None else cls(**values)
    except ConfigError:
        raise  # the section's own checks name their field
    except (TypeError, ValueError) as error:
        raise ConfigError(f"{where or 'the config'}: {error}") from error


def from_params(cls: type, params: dict, what: str) -> Any:
    """An instance of the parameter dataclass `cls` (an attack, a defender's settings) from
    keyword `params`: a parameter it has no field for is refused by name with those it takes,
    each value is converted to its field's type (`from_dict`), then the class's own checks run.
    `what` names the thing in the messages ("attack pgd", "defender jpeg")."""
    known = {field.name for field in dataclasses.fields(cls) if field.init}
    unknown = sorted(set(params) - known)
    if unknown:
        takes = f"it takes {', '.join(sorted(known))}" if known else "it takes none"
        raise ConfigError(f"{what} has no parameter {', '.join(unknown)}; {takes}")
    return from_dict(cls, dict(params), what)


def _pick(mapping: dict, keys: list, where: str) -> dict:
    """The entries `keys` of `mapping`, in that order (each value copied), or a ConfigError naming
    a key it lacks."""
    missing = [key for key in keys if key not in mapping]
    if missing:
        raise ConfigError(f"{where} picks {', '.join(map(str, missing))}, which it does not have; "
                          f"it has {', '.join(mapping)}")
    return {key: copy.deepcopy(mapping[key]) for key in keys}


def preset_names(folder: Path) -> tuple[str, ...]:
    """The presets in a `presets` folder: the names of its YAML files, sorted."""
    return tuple(sorted(path.stem for path in folder.glob("*.yaml")))


def load_preset(folder: Path, name: str, what: str) -> dict:
    """The settings of the preset `name` of `folder` (its YAML file), or a ConfigError listing the
    presets there; `what` names the kind of preset in the message."""
    if name not in preset_names(folder):
        raise ConfigError(f"unknown {what} {name!r}; choose from {', '.join(preset_names(folder))}")
    return load_yaml(folder / f"{name}.yaml")


def load_yaml(path: Path) -> dict:
    """The mapping in a YAML file, or a clear error."""
    if path.is_dir():
        raise ConfigError(f"config file {path} is a folder, not a file")
    if not path.is_file():
        raise ConfigError(f"config file {path} does not exist")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(error, "problem", None) or type(error).__name__
        raise ConfigError(f"config file {path} is not valid YAML{where}: {problem}") from error
    except UnicodeDecodeError as error:
        raise ConfigError(f"config file {path} is not text (UTF-8): {error.reason}") from error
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
    """Apply `section.field=value` assignments (`parse_assignment`) all together, so settings that
    are only valid together (an attack set and the attack its figures use) may be given together."""
    merged: dict = {}
    for assignment in assignments:
        key, value = parse_assignment(assignment)
        parts = key.split(".")
        node = merged
        for part in parts[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(f"override {assignment!r} sets a field inside {part}, which another override sets")
            node = child
        node[parts[-1]] = value
    return from_dict(cls, merged, "", base) if merged else base


def to_dict(config: Any) -> dict:
    """The config as plain data (for checkpoints and reports)."""
    return json.loads(json.dumps(dataclasses.asdict(config), default=str))
