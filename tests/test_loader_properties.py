"""Property-based tests of the loaders (Hypothesis): scenario documents (the shipped scenarios, mutated) and
campaign files (random, and mutated from the shipped ones) with wrong types, unknown keys, out-of-range
numbers, NaN and infinity, empty and huge lists and bad tags either load or give a ConfigError that names a
field, in one line of reasonable length; never another exception, never a hang. What loads holds no NaN or
infinity. The examples are drawn derandomized (the same on every run and machine); a defect they found is
kept as an @example."""

import contextlib
import dataclasses
import math
import re
import signal
import tempfile
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from pydrake.common.yaml import yaml_dump_typed

from aerobat_drake.config import ConfigError, parse_yaml
from aerobat_drake.scenario import load_scenario
from aerobat_drake.studies.campaign_file import MAX_FLIGHTS, load_campaign

ROOT = Path(__file__).resolve().parents[1]
SHIPPED_SCENARIOS = ("banking_turn.yaml", "banking_turn_cascade.yaml", "banking_turn_imu.yaml", "circle.yaml",
                     "waypoints.yaml", "two_axis_gimbal.yaml", "flapping.yaml")
SHIPPED_CAMPAIGNS = ("lateral_gust.yaml", "stuck_regulator.yaml", "sensor_noise.yaml", "smoke.yaml")
HANG_S = 30
"""An example that takes longer is a hang. (The slowest legitimate ones here: a scenario's list of 2000 entries,
parsed by PyYAML in pure Python three times, about 2 s; a campaign's of 10,000, about 5 s.)"""
MESSAGE_CHARACTERS = 600
"""A ConfigError's message, without the file's name, is at most this long (one readable line)."""
FIELD_NAMED = re.compile(r"\b(scenario|campaign)\b|the YAML( in .*)? (does not parse|is too large|is invalid)")
"""What a message names: a scenario or campaign field (its root, `scenario = ...` for a document that is no
mapping), or where the YAML does not parse."""

PNG_BYTES = b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe"
"""The start of a PNG file: no UTF-8 text."""


PROPERTY_SETTINGS = settings(derandomize=True, database=None, deadline=10_000, print_blob=True,
                             suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                                    HealthCheck.function_scoped_fixture])


class Tagged(dict):
    """A YAML mapping with a tag (``!CycleMPC {...}``), as the scenario's choices are written."""

    def __init__(self, tag: str, mapping: dict):
        super().__init__(mapping)
        self.tag = tag


@dataclasses.dataclass(frozen=True)
class NestedAliases:
    """Nine lists of nine lists ... `depth` deep, each written once in YAML and then named by aliases: a short
    text that stands for 9**(depth + 1) numbers (a "billion laughs"). (A class, so that Hypothesis shows an
    example that holds one by its depth, not by its 9**depth items.)"""

    depth: int

    def data(self) -> list:
        nested = [0.0] * 9
        for _ in range(self.depth):
            nested = [nested] * 9
        return nested


SELF_CONTAINING = [0.0]
SELF_CONTAINING.append(SELF_CONTAINING)
"""A list that holds itself (in YAML, an alias inside its own anchor)."""


class _Dumper(yaml.SafeDumper):
    pass


_Dumper.add_representer(Tagged, lambda dumper, value: dumper.represent_mapping(value.tag, dict(value)))
_Dumper.add_representer(NestedAliases, lambda dumper, value: dumper.represent_list(value.data()))


def dump(document) -> str:
    return yaml.dump(document, Dumper=_Dumper, sort_keys=False)


def tagged(data):
    """Drake's plain data (a tag as the entry "_tag") with the tags as Tagged mappings."""
    if isinstance(data, dict):
        rest = {key: tagged(value) for key, value in data.items() if key != "_tag"}
        return Tagged(data["_tag"], rest) if "_tag" in data else rest
    if isinstance(data, list):
        return [tagged(item) for item in data]
    return data


def scenario_document(name: str):
    """The whole scenario of a shipped file, as plain data with its tags (every field written out)."""
    return tagged(parse_yaml(yaml_dump_typed(load_scenario(ROOT / "scenarios" / name))))


SCENARIO_DOCUMENTS = {name: scenario_document(name) for name in SHIPPED_SCENARIOS}


class Hang(AssertionError):
    pass


@contextlib.contextmanager
def within(seconds: float):
    """Fails with Hang if the block takes longer than `seconds` (SIGALRM; the tests run in the main thread)."""
    def alarm(signum, frame):
        raise Hang(f"did not finish within {seconds} s")

    previous = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def numbers_of(value):
    """Every number in a loaded config (dataclasses, pydrake structs, lists), depth first."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return
    if isinstance(value, (int, float)):
        yield value
    elif dataclasses.is_dataclass(value):
        for field in dataclasses.fields(value):
            yield from numbers_of(getattr(value, field.name))
    elif hasattr(type(value), "__fields__") and isinstance(type(value).__fields__, tuple):
        for field in type(value).__fields__:
            yield from numbers_of(getattr(value, field.name))
    elif isinstance(value, (list, tuple, np.ndarray)):
        for item in value:
            yield from numbers_of(item)


def check_loads_or_names_a_field(load, where: str = ""):
    """Runs `load()`; returns what it loaded (with only finite numbers), or None for a ConfigError that names a
    field in one line of reasonable length. Any other exception, or a hang, fails."""
    with within(HANG_S):
        try:
            loaded = load()
        except ConfigError as e:
            message = str(e).replace(where, "")
            assert FIELD_NAMED.search(message), message[:1000]
            assert "\n" not in message and len(message) <= MESSAGE_CHARACTERS, message[:1000]
            return None
    bad = [number for number in numbers_of(loaded) if isinstance(number, float) and not math.isfinite(number)]
    assert not bad, f"loaded with {bad}"
    return loaded


# Values of the wrong kind, and numbers that no field takes.
NASTY_NUMBERS = st.sampled_from([math.nan, math.inf, -math.inf, 0, -0.0, -1, 1e308, -1e308, 5e-324, 10 ** 400,
                                 -(10 ** 400), 2 ** 63, 2 ** 64, -(2 ** 63) - 1, 2 ** 31, 1e-300, 1e300])
SCALARS = st.one_of(
    st.none(), st.booleans(), st.integers(), NASTY_NUMBERS,
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(st.characters(exclude_categories=("Cs",)), max_size=12),
    st.sampled_from(["", "yes", "no", "1e-4", "1.5", ".nan", "!Bogus", "left_l3b", "fast", "paper", "~", "0x10",
                     "/", ".", "..", "\x00", "banking_turn.yaml"]))
HUGE_SIZES = st.integers(1000, 2000)
"""The lengths of a huge list in a scenario (whose lists hold 2 to 32 entries)."""
CAMPAIGN_HUGE_SIZES = st.integers(MAX_FLIGHTS + 1, MAX_FLIGHTS + 100)
"""The lengths of a huge list in a campaign: more entries than flights a campaign may have (a shorter one is a
campaign of that many flights, minutes of work to validate, not a bad input)."""


def huge_lists(sizes):
    return st.builds(lambda value, n: [value] * n, st.one_of(st.just(0.0), st.just(1.0), SCALARS), sizes)


HUGE_LISTS = huge_lists(HUGE_SIZES)


BIG_VALUES = st.one_of(HUGE_LISTS, st.builds(NestedAliases, st.integers(5, 8)))
CAMPAIGN_BIG_VALUES = st.one_of(huge_lists(CAMPAIGN_HUGE_SIZES), st.builds(NestedAliases, st.integers(5, 8)))
"""Values that are large to read: a huge list, or aliases nested in aliases."""


def values(depth: int = 2):
    """Any YAML value: scalars, lists (empty or small), mappings and tagged mappings."""
    leaves = st.one_of(SCALARS, st.just([]), st.just({}))
    if depth == 0:
        return leaves
    inner = values(depth - 1)
    keys = st.one_of(st.text(st.characters(exclude_categories=("Cs",)), max_size=8), st.integers(), st.booleans())
    return st.one_of(
        leaves, st.lists(inner, max_size=5),
        st.dictionaries(keys, inner, max_size=3),
        st.builds(Tagged, st.sampled_from(["!CycleMPC", "!Collocation", "!Cascade", "!Circle", "!FigureEight",
                                           "!Waypoints", "!Bogus", "!PlantConfig", "!!str", "!!int"]),
                  st.dictionaries(st.text(max_size=8), inner, max_size=3)))


def node_paths(document, path=()):
    """The path of every node of `document` (keys of mappings, indices of lists), parents first."""
    yield path
    if isinstance(document, dict):
        for key, value in document.items():
            yield from node_paths(value, (*path, key))
    elif isinstance(document, list):
        for i, value in enumerate(document):
            yield from node_paths(value, (*path, i))


def at(document, path):
    for step in path:
        document = document[step]
    return document


def copy_tree(value):
    if isinstance(value, Tagged):
        return Tagged(value.tag, {k: copy_tree(v) for k, v in value.items()})
    if isinstance(value, dict):
        return {k: copy_tree(v) for k, v in value.items()}
    if isinstance(value, list):
        return [copy_tree(v) for v in value]
    return value


@dataclasses.dataclass(frozen=True)
class Edit:
    """One mutation of a document: at the node `path` (keys and indices), `kind` with `value`."""

    kind: str
    """"set" (the node becomes `value`), "add" (the mapping gets the key `value[0]` = `value[1]`), "delete",
    "extend" (the list gets `value` at its end), "cut" (the list loses its item `value`), "tag" (the mapping
    gets the tag `value`, None: loses it)."""
    path: tuple
    value: object = None


def apply(document, edits):
    """A copy of `document` with the `edits` made in turn."""
    document = copy_tree(document)
    for edit in edits:
        parent, name = (at(document, edit.path[:-1]), edit.path[-1]) if edit.path else (None, None)
        node = at(document, edit.path)
        if edit.kind == "set":
            parent[name] = copy_tree(edit.value)
        elif edit.kind == "add":
            node[edit.value[0]] = copy_tree(edit.value[1])
        elif edit.kind == "delete":
            del parent[name]
        elif edit.kind == "extend":
            node.extend(copy_tree(edit.value))
        elif edit.kind == "cut":
            del node[edit.value]
        elif edit.kind == "tag":
            parent[name] = dict(node) if edit.value is None else Tagged(edit.value, node)
    return document


def is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


@st.composite
def edits(draw, document, big=BIG_VALUES, huge_sizes=HUGE_SIZES, count=st.integers(1, 3)):
    """One to three random edits of `document`: a node replaced by any value, a number made NaN, infinite,
    huge, tiny or negative, an unknown key added, a key deleted, a list emptied, cut, grown or made huge, a
    mapping's tag changed, added or removed."""
    made = []
    for _ in range(draw(count)):
        paths = list(node_paths(document))[1:]
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        node = at(document, path)
        parent = at(document, path[:-1])
        options = ["set", "set", "set", "tag", "big"]
        if is_number(node):
            options.append("number")
        if isinstance(node, dict):
            options.append("add")
        if isinstance(parent, dict):
            options.append("delete")
        if isinstance(node, list):
            options.extend(["empty", "cut", "grow", "huge"])
        kind = draw(st.sampled_from(options))
        if kind == "set":
            edit = Edit("set", path, draw(values()))
        elif kind == "big":
            edit = Edit("set", path, draw(big))
        elif kind == "number":
            edit = Edit("set", path, draw(st.one_of(NASTY_NUMBERS, st.sampled_from(scaled(node)))))
        elif kind == "add":
            edit = Edit("add", path, (draw(st.text(st.characters(exclude_categories=("Cs",)), min_size=1,
                                                    max_size=10)), draw(values(1))))
        elif kind == "delete":
            edit = Edit("delete", path)
        elif kind == "empty":
            edit = Edit("set", path, [])
        elif kind == "cut":
            edit = Edit("cut", path, draw(st.integers(0, len(node) - 1))) if node else Edit("set", path, [])
        elif kind in ("grow", "huge"):
            item = node[-1] if node else draw(SCALARS)
            edit = Edit("extend", path, [item] * (1 if kind == "grow" else draw(huge_sizes)))
        elif isinstance(node, Tagged) and draw(st.booleans()):
            edit = Edit("tag", path, None)
        elif isinstance(node, dict):
            edit = Edit("tag", path, draw(st.sampled_from(["!CycleMPC", "!Collocation", "!Cascade", "!Circle",
                                                           "!Waypoints", "!Bogus", "!SimulatorConfig"])))
        else:
            edit = Edit("set", path, draw(values()))
        document = apply(document, [edit])
        made.append(edit)
    return made


def scaled(number) -> list:
    """`number` negated, zeroed and scaled by 1e-9, 1e9 and 1e300 (as far as a float holds them)."""
    candidates = [-number, 0 * number]
    for factor in (1e-9, 1e9, 1e300):
        try:
            candidates.append(number * factor)
        except OverflowError:
            pass
    return candidates


@st.composite
def mutations(draw, documents: dict, **edit_options):
    """(the name of one of `documents`, its edits (`edits` with `edit_options`), where its YAML text is cut or
    None)."""
    name = draw(st.sampled_from(sorted(documents)))
    made = draw(edits(documents[name], **edit_options))
    cut = draw(st.one_of(st.none(), st.floats(0, 1)))
    return name, made, cut


def mutated_text(documents: dict, mutation) -> str:
    name, made, cut = mutation
    text = dump(apply(documents[name], made))
    return text if cut is None else text[:int(cut * len(text))]


@settings(PROPERTY_SETTINGS, max_examples=300)
@given(mutations(SCENARIO_DOCUMENTS))
@example(("banking_turn.yaml", [Edit("set", ("duration",), None)], None))  # RuntimeError in Drake's loader
@example(("banking_turn.yaml", [Edit("set", ("plant", "model"), None)], None))  # AssertionError
@example(("banking_turn.yaml", [Edit("set", ("wind",), None)], None))  # TypeError
@example(("banking_turn.yaml", [Edit("set", ("duration",), [0.0] * 3000)], None))  # a 15,000-character message
@example(("banking_turn.yaml", [Edit("set", ("simulator", "accuracy"), math.nan)], None))  # loaded
@example(("banking_turn.yaml", [Edit("set", ("simulator", "start_time"), math.inf)], None))  # loaded
@example(("banking_turn.yaml", [Edit("set", ("duration",), 10 ** 400)], None))  # OverflowError
@example(("two_axis_gimbal.yaml", [Edit("set", ("trim", "speed_range"), [])], None))  # TypeError
def test_mutated_scenario_documents_load_or_name_a_field(mutation):
    text = mutated_text(SCENARIO_DOCUMENTS, mutation)
    check_loads_or_names_a_field(lambda: load_scenario(data=text))


@settings(PROPERTY_SETTINGS, max_examples=100)
@given(st.dictionaries(st.sampled_from(["duration", "plant", "wind", "controller", "path", "reference", "initial",
                                        "fidelity", "simulator", "regulator_faults", "sensing", "log_period",
                                        "base_scenario", "trim", "generator", "visualization"]) | st.text(max_size=8),
                       st.one_of(values(), values(), values(), BIG_VALUES), max_size=4))
@example(document={0: 1.0})  # AttributeError in Drake's yaml_load_data
@example(document={"wind": NestedAliases(8)})  # 435,848,050 values: a hang
@example(document={"wind": SELF_CONTAINING})  # an endless walk
def test_random_scenario_documents_load_or_name_a_field(document):
    check_loads_or_names_a_field(lambda: load_scenario(data=dump(document)))


@settings(PROPERTY_SETTINGS, max_examples=50)
@given(st.one_of(SCALARS, st.sampled_from(["scenarios", "scenarios/banking_turn.yaml", "figure.png", "notes.md",
                                            "x" * 5000, "scenario.yaml"])))
@example(base="0")  # FileNotFoundError
@example(base="scenarios")  # IsADirectoryError
@example(base="x" * 5000)  # OSError: File name too long
@example(base="figure.png")  # UnicodeDecodeError
def test_a_scenario_file_whose_base_scenario_is_anything_loads_or_names_a_field(base):
    with tempfile.TemporaryDirectory() as folder:
        (Path(folder) / "scenarios").symlink_to(ROOT / "scenarios")
        (Path(folder) / "figure.png").write_bytes(PNG_BYTES)
        (Path(folder) / "notes.md").write_text("# not a scenario\n")
        path = Path(folder) / "scenario.yaml"
        path.write_text(dump({"base_scenario": base, "duration": 0.5}))
        check_loads_or_names_a_field(lambda: load_scenario(path))


def campaign_document(name: str):
    """A shipped campaign with at most two random samples, two seeds and three cases and grid values each (a
    few flights, quick to load)."""
    document = yaml.safe_load((ROOT / "campaigns" / name).read_text())
    variations = document.get("variations", {})
    if "random" in variations:
        variations["random"]["samples"] = min(variations["random"]["samples"], 2)
    if "cases" in variations:
        variations["cases"] = variations["cases"][:3]
    for path, grid_values in variations.get("grid", {}).items():
        variations["grid"][path] = grid_values[:3]
    if "seeds" in document:
        document["seeds"] = min(document["seeds"], 2) if isinstance(document["seeds"], int) else document["seeds"][:2]
    return document


CAMPAIGN_DOCUMENTS = {name: campaign_document(name) for name in SHIPPED_CAMPAIGNS}
SMALL_LISTS = dict(min_size=0, max_size=3)
OVERRIDE_PATHS = st.sampled_from(["disturbances.gust.amplitude", "disturbances.gust.start", "duration",
                                  "regulator_faults.stuck_regulator", "regulator_faults.stuck_mode", "sensor_noise.seed",
                                  "sensor_noise.attitude_std", "wind", "plant", "plant.time_step", "controller",
                                  "controller.horizon", "nothing.here", "", ".", "a..b", "initial.wagner_states"])
OVERRIDE_KEYS = st.one_of(OVERRIDE_PATHS, st.text(max_size=10), st.integers(), st.booleans(), st.none())


def campaign_values():
    """Random campaign documents: every field optional, each with values of its kind or of any kind."""
    override_values = st.one_of(SCALARS, st.lists(SCALARS, max_size=3), st.dictionaries(st.text(max_size=5), SCALARS,
                                                                                       max_size=2))
    overrides = st.dictionaries(OVERRIDE_KEYS, override_values, max_size=3)
    random_spec = st.one_of(
        st.fixed_dictionaries({"uniform": st.one_of(st.lists(st.one_of(NASTY_NUMBERS, st.floats()), min_size=0,
                                                             max_size=3), SCALARS)}),
        st.fixed_dictionaries({"choice": st.one_of(st.lists(SCALARS, **SMALL_LISTS), SCALARS, CAMPAIGN_BIG_VALUES)}),
        st.dictionaries(st.text(max_size=8), values(1), max_size=2))
    variations = st.fixed_dictionaries({}, optional={
        "cases": st.one_of(st.lists(overrides, **SMALL_LISTS), SCALARS, CAMPAIGN_BIG_VALUES),
        "grid": st.one_of(st.dictionaries(OVERRIDE_KEYS, st.one_of(st.lists(override_values, **SMALL_LISTS), SCALARS,
                                                                      CAMPAIGN_BIG_VALUES), max_size=2), SCALARS),
        "random": st.one_of(st.fixed_dictionaries({}, optional={
            "samples": st.one_of(st.integers(-2, 3), NASTY_NUMBERS, SCALARS, st.sampled_from([10 ** 6, 10 ** 12])),
            "seed": st.one_of(st.integers(-2, 5), NASTY_NUMBERS, SCALARS),
            "fields": st.one_of(st.dictionaries(OVERRIDE_KEYS, random_spec, max_size=2), SCALARS)}), SCALARS),
        "unknown": values(1)})
    return st.fixed_dictionaries({}, optional={
        "base_scenario": st.one_of(st.sampled_from(["../scenarios/banking_turn.yaml", "../scenarios", "../notes.md",
                                                    "../figure.png", "../nowhere.yaml", "x" * 5000]), SCALARS,
                                   st.dictionaries(st.sampled_from(["duration", "plant", "wind", "fidelity"]),
                                                   values(1), max_size=2)),
        "duration": st.one_of(st.floats(0.01, 10), NASTY_NUMBERS, SCALARS),
        "fidelity": st.one_of(st.sampled_from(["fast", "paper", "slow"]), SCALARS),
        "variations": st.one_of(variations, SCALARS),
        "seeds": st.one_of(st.integers(-2, 3), NASTY_NUMBERS, st.lists(st.one_of(st.integers(-1, 9), SCALARS),
                                                                       **SMALL_LISTS),
                           st.sampled_from([10 ** 6, 10 ** 12]), SCALARS),
        "seed": SCALARS})


@pytest.fixture(scope="module")
def campaign_folder():
    """A folder `campaigns/` for the campaign files beside a link `scenarios/` to the shipped scenarios (their
    relative base scenarios are found as from the shipped campaigns), a text file and a binary one."""
    with tempfile.TemporaryDirectory() as root:
        root = Path(root)
        (root / "scenarios").symlink_to(ROOT / "scenarios")
        (root / "campaigns").mkdir()
        (root / "notes.md").write_text("# not a scenario\n")
        (root / "figure.png").write_bytes(PNG_BYTES)
        yield root / "campaigns"


def check_campaign(folder: Path, document):
    """Writes `document` as a campaign file in `folder` and loads it."""
    path = folder / "campaign.yaml"
    path.write_text(document if isinstance(document, str) else dump(document))
    check_loads_or_names_a_field(lambda: load_campaign(path), where=f" in {path}")


@settings(PROPERTY_SETTINGS, max_examples=150)
@given(campaign_values())
@example(document={"base_scenario": "../scenarios"})  # IsADirectoryError
@example(document={"base_scenario": "../figure.png"})  # UnicodeDecodeError
@example(document={"seeds": [[1]]})  # TypeError: unhashable type
@example(document={"seeds": 1_000_000})  # a million flights built before any is flown
@example(document={"variations": {"random": {"samples": 10 ** 12, "fields": {"disturbances.gust.start": {"uniform": [1.0, 2.0]}}}}})
@example(document={"variations": {"grid": {"disturbances.gust.amplitude": [0.5] * 200, "sensor_noise.seed": list(range(200))}}})
def test_random_campaign_documents_load_or_name_a_field(campaign_folder, document):
    check_campaign(campaign_folder, document)


@settings(PROPERTY_SETTINGS, max_examples=60)
@given(mutations(CAMPAIGN_DOCUMENTS, big=st.builds(NestedAliases, st.integers(5, 8)), huge_sizes=CAMPAIGN_HUGE_SIZES))
@example(mutation=("lateral_gust.yaml", [Edit("set", ("base_scenario",), {0: None})], None))  # AttributeError
def test_mutated_campaign_documents_load_or_name_a_field(campaign_folder, mutation):
    check_campaign(campaign_folder, mutated_text(CAMPAIGN_DOCUMENTS, mutation))


@settings(PROPERTY_SETTINGS, max_examples=20)
@given(st.sampled_from(["wind: {open}0.0{close}", "plant: {open}0.0{close}", "{open}{close}"]),
       st.sampled_from([("[", "]"), ("{a: ", "}"), ("[{a: ", "}]")]), st.integers(1, 3000))
@example("wind: {open}0.0{close}", ("[", "]"), 2000)  # RecursionError in PyYAML
def test_deeply_nested_yaml_loads_or_names_a_field(template, brackets, depth):
    text = template.format(open=brackets[0] * depth, close=brackets[1] * depth)
    check_loads_or_names_a_field(lambda: load_scenario(data=text))
