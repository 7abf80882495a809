"""Typed configuration: validation helpers and YAML loading.

Each system's config dataclass lives beside the system (``PlantConfig`` in plant.py, ``AeroConfig`` in
aero/indicial_aero.py, ...) and has a ``validate(path)`` method that calls the ``check_*`` helpers here. Loading goes
through :func:`load_typed`, which first walks the YAML against the dataclass so that an unknown key, a
wrong type or an unknown tag is reported with its full path (``scenario.plant.time_step``), then loads it
with Drake's ``yaml_load_typed`` and validates the ranges.

Loading is layered, as Drake's ``yaml_load_typed(..., defaults=...)``: a file over the defaults (or over
given `defaults`), then data over the file. A field whose type is a choice (a ``typing.Union`` of config
dataclasses, e.g. the scenario's controller) takes Drake's variant syntax, the chosen type's name as a
YAML tag (``controller: !Collocation {...}``); a mapping without a tag keeps the type of the value it is
merged into.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import typing
from pathlib import Path

import yaml
from pydrake.common import pretty_class_name
from pydrake.common.yaml import yaml_load_data, yaml_load_typed


MESSAGE_CHARACTERS = 500
"""A ConfigError's message is at most this long: a longer one (a list of thousands of numbers quoted in it) is
cut in its middle, keeping its start (the field) and its end (what the field must be, and the file)."""


class ConfigError(ValueError):
    """A configuration value that is unknown, of the wrong type, or outside its physical range; its message is
    at most MESSAGE_CHARACTERS long."""

    def __init__(self, message: str):
        message = str(message)
        if len(message) > MESSAGE_CHARACTERS:
            head, tail = MESSAGE_CHARACTERS * 2 // 5, MESSAGE_CHARACTERS * 2 // 5
            message = f"{message[:head]} … ({len(message) - head - tail} characters left out) … {message[-tail:]}"
        super().__init__(message)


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


def check_interval(path: str, interval, within: tuple[float, float] | None = None) -> None:
    """Requires an interval [low, high]: two finite numbers with low < high (inside `within`, if given)."""
    if not (len(interval) == 2 and all(math.isfinite(v) for v in interval) and interval[0] < interval[1]):
        _fail(path, list(interval), "must be an interval [min, max] with min < max")
    low, high = interval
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


def _is_finite(number: int | float) -> bool:
    """Whether `number` is a finite float, or an int that one holds (|n| <= 1.8e308)."""
    try:
        return math.isfinite(float(number))
    except OverflowError:
        return False


def _choices(schema) -> list | None:
    """The config dataclasses of a choice (a Union of them, None aside), or None if `schema` is no choice."""
    if typing.get_origin(schema) is not typing.Union:
        return None
    options = [a for a in typing.get_args(schema) if a is not type(None)]
    return options if len(options) > 1 and all(dataclasses.is_dataclass(a) for a in options) else None


def _check_yaml_against_schema(data, schema, path: str, current=None) -> None:
    """Names the first unknown key, mistyped scalar or unknown tag in `data` by its full path. `current`:
    the value `data` will be merged into (it decides the type of an untagged choice); a choice's mapping
    gets the tag of its type (its "_tag" entry, as Drake's loader reads tags)."""
    options = _choices(schema)
    if data is None and typing.get_origin(schema) is typing.Union and type(None) in typing.get_args(schema):
        return  # (any other field given no value fails below, as a value of the wrong type)
    if options is not None:
        if not isinstance(data, dict):
            _fail(path, data, f"must be a mapping, tagged with one of {[f'!{a.__name__}' for a in options]}")
        tag = data.get("_tag")
        if tag is None:
            chosen = type(current) if type(current) in options else options[0]
            data["_tag"] = f"!{pretty_class_name(chosen)}"
        else:
            names = {f"!{pretty_class_name(a)}": a for a in options}
            if tag not in names:
                raise ConfigError(f"{path} has the tag {tag}, which is none of the choices {sorted(names)}")
            chosen = names[tag]
        _check_yaml_against_schema({k: v for k, v in data.items() if k != "_tag"}, chosen, path,
                                   current if isinstance(current, chosen) else None)
        return
    if isinstance(data, dict) and "_tag" in data:
        raise ConfigError(f"{path} has the tag {data['_tag']}, but it is not a choice of types")
    if dataclasses.is_dataclass(schema):
        if not isinstance(data, dict):
            _fail(path, data, f"must be a mapping of the fields of {schema.__name__}")
        hints = typing.get_type_hints(schema)
        known = {f.name for f in dataclasses.fields(schema)}
        for key, value in data.items():
            if key not in known:
                raise ConfigError(f"{path}.{key} is not a known field; the fields of {path} are {sorted(known)}")
            _check_yaml_against_schema(value, hints[key], f"{path}.{key}",
                                       None if current is None else getattr(current, key))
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
            _check_yaml_against_schema(data, options[0], path, current)
    elif schema is float:
        if isinstance(data, bool) or not isinstance(data, (int, float)):
            _fail(path, data, "must be a number")
        if not _is_finite(data):
            _fail(path, data, "must be a finite number")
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


def read_yaml_text(path: str | Path) -> str:
    """The text of the YAML file at `path`.

    Raises:
        ConfigError: it is not UTF-8 text ("the YAML in <path> does not parse: ...").
        OSError: it cannot be read (as Path.read_text: missing, a folder, ...).
    """
    try:
        return Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError(f"the YAML in {path} does not parse: it is not UTF-8 text (byte {e.start} is "
                          f"{e.object[e.start:e.start + 1]!r})") from None


def named_file(field: str, value: str, path: str | Path, where: str = "") -> Path:
    """`path`, the file that the config field `field` (= `value`) names, if there is a file there.

    Raises:
        ConfigError: naming the field, if there is none (missing, a folder, a name no file can have).
    """
    try:
        if Path(path).is_file():
            return Path(path)
        reason = "no such file"
    except (OSError, ValueError) as e:  # (a name too long, a NUL in it)
        reason = getattr(e, "strerror", None) or str(e)
    raise ConfigError(f"{field} = {value!r} is invalid: {path}: {reason}{where}")


MAX_YAML_VALUES = 1_000_000
"""The most values (scalars, lists and mappings, an alias's counted as often as it is used) a YAML document may
stand for: aliases nested in aliases can make a short text stand for billions, which no loader walks."""


def _values_in(data) -> int:
    """How many values `data` (lists and mappings) holds, each shared list or mapping counted once per use; in
    time linear in its distinct values.

    Raises:
        ConfigError: `data` holds itself (an alias inside its own anchor).
    """
    counts: dict[int, int] = {}
    open_nodes: set[int] = set()  # the ancestors of what is being counted (depth first)
    pending = [(data, False)]
    while pending:
        node, children_counted = pending.pop()
        if not isinstance(node, (list, dict)) or id(node) in counts:
            continue
        children = list(node.values()) if isinstance(node, dict) else node
        if children_counted:
            counts[id(node)] = 1 + sum(counts.get(id(child), 1) for child in children)
            open_nodes.discard(id(node))
            continue
        if id(node) in open_nodes:
            raise ConfigError("the YAML is invalid: an alias stands inside its own anchor")
        open_nodes.add(id(node))
        pending.append((node, True))
        pending.extend((child, False) for child in children)
    return counts.get(id(data), 1)


def parse_yaml(text: str, where: str = ""):
    """The YAML document in `text` as plain data, as Drake reads it: a tagged mapping with its tag under
    "_tag", the document's top-level keys that start with "_" (anchors, templates) dropped; `where` (e.g. " in campaign.yaml") ends the error message.

    Raises:
        ConfigError: the YAML does not parse, with the problem and its line and column.
    """
    try:
        data = yaml_load_data(text, private=True)
    except yaml.YAMLError as e:
        raise ConfigError(f"the YAML{where} does not parse: {_yaml_problem(e)}") from e
    except RecursionError:  # (PyYAML reads nested lists and mappings by recursion)
        raise ConfigError(f"the YAML{where} does not parse: it nests lists or mappings too deep") from None
    try:
        values = _values_in(data)
    except ConfigError as e:
        raise ConfigError(f"{e}{where}") from None
    if values > MAX_YAML_VALUES:
        raise ConfigError(f"the YAML{where} is too large: its aliases stand for {values} values, more than "
                          f"{MAX_YAML_VALUES}")
    if isinstance(data, dict):  # (Drake's own dropping fails on a key that is no string)
        data = {key: value for key, value in data.items() if not (isinstance(key, str) and key.startswith("_"))}
    return data


def load_typed(schema, *, filename: str | Path | None = None, data: str | None = None, defaults=None,
               path: str = "scenario"):
    """Loads a config dataclass in layers, then validates it: the YAML file `filename` over `defaults`
    (default: the schema's defaults), then the YAML string `data` over that (either may be omitted).

    Raises:
        ConfigError: naming the full path of an unknown key, a wrong type, an unknown tag or an
            out-of-range value (and the file, for a file's).
    """
    config = copy.deepcopy(defaults) if defaults is not None else schema()
    where = f" in {filename}" if filename is not None else ""
    layers = [(read_yaml_text(filename), where)] if filename is not None else []
    if data is not None:
        layers.append((data, ""))
    for text, layer_where in layers:
        raw = parse_yaml(text, layer_where)
        if raw is None:
            continue
        try:
            _check_yaml_against_schema(raw, schema, path, config)
        except ConfigError as e:
            raise ConfigError(f"{e}{layer_where}") from None
        # The tags of untagged choices are now in the data: load it, with them, over what is there.
        config = yaml_load_typed(schema=schema, data=yaml.safe_dump(raw), defaults=config)
    try:
        validate(config, path)
    except ConfigError as e:
        raise ConfigError(f"{e}{where}") from None
    return config
