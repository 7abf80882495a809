"""Typed configuration: validation helpers and YAML loading.

Each system's config dataclass lives beside the system (``PlantConfig`` in plant.py, ``AeroConfig`` in
aero.py, ...) and has a ``validate(path)`` method that calls the ``check_*`` helpers here. Loading goes
through :func:`load_typed`, which first walks the YAML against the dataclass so that an unknown key or a
wrong type is reported with its full path (``scenario.plant.time_step``), then loads it with Drake's
``yaml_load_typed`` and validates the ranges.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from pathlib import Path

import yaml
from pydrake.common.yaml import yaml_load_typed


class ConfigError(ValueError):
    """A configuration value that is unknown, of the wrong type, or outside its physical range."""


def _fail(path: str, value, allowed: str):
    raise ConfigError(f"{path} = {value!r} is invalid: {allowed}")


def check_positive(path: str, value: float) -> None:
    """Requires a finite value > 0."""
    if not (math.isfinite(value) and value > 0):
        _fail(path, value, "must be a finite number > 0")


def check_nonnegative(path: str, value: float) -> None:
    """Requires a finite value >= 0."""
    if not (math.isfinite(value) and value >= 0):
        _fail(path, value, "must be a finite number >= 0")


def check_range(path: str, value: float, low: float, high: float) -> None:
    """Requires low <= value <= high."""
    if not (math.isfinite(value) and low <= value <= high):
        _fail(path, value, f"must lie in [{low}, {high}]")


def check_interval(path: str, low: float, high: float, within: tuple[float, float] | None = None) -> None:
    """Requires an interval [low, high] with low < high (and inside `within`, if given)."""
    if not (math.isfinite(low) and math.isfinite(high) and low < high):
        _fail(path, [low, high], "must be an interval [min, max] with min < max")
    if within is not None and not (within[0] <= low and high <= within[1]):
        _fail(path, [low, high], f"must lie inside [{within[0]}, {within[1]}]")


def check_choice(path: str, value: str, choices: typing.Iterable[str]) -> None:
    """Requires one of `choices`."""
    choices = tuple(choices)
    if value not in choices:
        _fail(path, value, f"must be one of {list(choices)}")


def check_seed(path: str, value) -> None:
    """Requires an integer >= 0 (a random generator's seed)."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        _fail(path, value, "must be an integer >= 0")


def check_length(path: str, values, length: int) -> None:
    """Requires a sequence of exactly `length` finite numbers."""
    if len(values) != length or not all(math.isfinite(v) for v in values):
        _fail(path, list(values), f"must be a list of {length} finite numbers")


def _check_yaml_against_schema(data, schema, path: str) -> None:
    """Names the first unknown key or mistyped scalar in `data` by its full path."""
    if data is None:
        return
    if dataclasses.is_dataclass(schema):
        if not isinstance(data, dict):
            _fail(path, data, f"must be a mapping of the fields of {schema.__name__}")
        hints = typing.get_type_hints(schema)
        known = {f.name for f in dataclasses.fields(schema)}
        for key, value in data.items():
            if key not in known:
                raise ConfigError(f"{path}.{key} is not a known field; the fields of {path} are {sorted(known)}")
            _check_yaml_against_schema(value, hints[key], f"{path}.{key}")
        return
    if hasattr(schema, "__fields__") and isinstance(schema.__fields__, tuple):  # a C++ struct bound by pydrake
        if not isinstance(data, dict):
            _fail(path, data, f"must be a mapping of the fields of {schema.__name__}")
        hints = {f.name: f.type for f in schema.__fields__}
        for key, value in data.items():
            if key not in hints:
                raise ConfigError(f"{path}.{key} is not a known field; the fields of {path} are {sorted(hints)}")
            _check_yaml_against_schema(value, hints[key], f"{path}.{key}")
        return
    origin = typing.get_origin(schema)
    args = typing.get_args(schema)
    if origin in (list, tuple, typing.List, typing.Tuple) and args:
        if not isinstance(data, list):
            _fail(path, data, "must be a list")
        for i, item in enumerate(data):
            _check_yaml_against_schema(item, args[0], f"{path}[{i}]")
    elif origin in (dict, typing.Dict) and len(args) == 2:
        if not isinstance(data, dict):
            _fail(path, data, "must be a mapping")
        for key, item in data.items():
            _check_yaml_against_schema(item, args[1], f"{path}.{key}")
    elif origin is typing.Union:
        options = [a for a in args if a is not type(None)]
        if len(options) == 1:
            _check_yaml_against_schema(data, options[0], path)
    elif schema is float:
        if isinstance(data, bool) or not isinstance(data, (int, float)):
            _fail(path, data, "must be a number")
    elif schema is int:
        if isinstance(data, bool) or not isinstance(data, int):
            _fail(path, data, "must be an integer")
    elif schema is bool:
        if not isinstance(data, bool):
            _fail(path, data, "must be true or false")
    elif schema is str:
        if not isinstance(data, str):
            _fail(path, data, "must be a string")


def validate(config, path: str) -> None:
    """Runs `validate(path)` of every nested config dataclass, then `config.validate(path)`."""
    for field in dataclasses.fields(config):
        value = getattr(config, field.name)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            validate(value, f"{path}.{field.name}")
    own = getattr(config, "validate", None)
    if own is not None:
        own(path)


def _yaml_problem(error) -> str:
    """A YAML parse error in one line: what is wrong and where ("expected ... at line 3, column 2")."""
    problem, mark = getattr(error, "problem", None), getattr(error, "problem_mark", None)
    if problem is None or mark is None:
        return str(error)
    return f"{problem} at line {mark.line + 1}, column {mark.column + 1}"


def parse_yaml(text: str, where: str = ""):
    """The YAML document in `text` as plain data; `where` (e.g. " in campaign.yaml") ends the error message.

    Raises:
        ConfigError: the YAML does not parse, with the problem and its line and column.
    """
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ConfigError(f"the YAML{where} does not parse: {_yaml_problem(e)}") from e


def load_typed(schema, *, filename: str | Path | None = None, data: str | None = None, path: str = "scenario"):
    """Loads a config dataclass from a YAML file or string, then validates it.

    Raises:
        ConfigError: naming the full path of an unknown key, a wrong type or an out-of-range value.
    """
    if (filename is None) == (data is None):
        raise ValueError("give exactly one of filename and data")
    text = Path(filename).read_text() if filename is not None else data
    where = f" in {filename}" if filename is not None else ""
    raw = parse_yaml(text, where)
    try:
        _check_yaml_against_schema(raw, schema, path)
    except ConfigError as e:
        raise ConfigError(f"{e}{where}") from None
    config = yaml_load_typed(schema=schema, data=text) if raw is not None else schema()
    try:
        validate(config, path)
    except ConfigError as e:
        raise ConfigError(f"{e}{where}") from None
    return config
