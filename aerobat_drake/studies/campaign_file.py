"""A robustness campaign's file: a base scenario and its variations, read and expanded into validated flights.

A campaign file (YAML; every entry optional):

    base_scenario: ../scenarios/banking_turn.yaml  # a scenario file (relative to this file), or a mapping of
                                                   # scenario fields; default: the code's defaults
    duration: 4.0                                  # every flight's scenario.duration, s
    fidelity: fast                                 # the flights' fidelity profile (aerobat_drake.scenario):
                                                   # "fast" (the default) or "paper"
    variations:                                    # the flights are the product of these three
      cases:                                       #   a list of sets of overrides
        - {regulator_faults.stuck_regulator: left_l3b}
        - {regulator_faults.stuck_regulator: left_l3b, regulator_faults.stuck_mode: max}
      grid:                                        #   every combination of the listed values
        disturbances.gust.amplitude: [0.0, 0.5, 1.0]
      random:                                      #   N samples drawn with a seed, the same N for every
        samples: 10                                #   case and grid point
        seed: 0
        fields:
          disturbances.gust.start: {uniform: [1.3, 3.5]}
          regulator_faults.stuck_mode: {choice: [hold, max]}
    seeds: 5                                       # each flight once per seed (a count N: 0 … N−1, or a
                                                   # list), which sets every field of SEED_FIELDS

An override names a scenario field by its dotted path and replaces the base's value there (a mapping is
merged into the base's mapping): the overrides are a layer of YAML loaded over the base scenario
(config.load_typed). A case with a grid point is one *variation*; its random samples and
seeds are repeats of it, and the summary gives, per variation, the share of its flights that meet the
paper's roll criteria (`analysis.meets_roll_criteria`: no tumble, roll RMS error ≤ 3° and max ≤ 8° over
1.3–3.8 s).

`load_campaign` builds and validates every flight's scenario before any flight runs, so a bad campaign
file fails at once with the campaign field named. Each flight's id is a hash of its whole scenario, so a
finished flight is recognised whatever campaign file asks for it again. The settings of a perturbation
that is off (a gust of amplitude zero, noise of zero intensity, no stuck regulator) are reset to their
defaults first, so that flights that differ only there are one flight: a zero-amplitude gust at ten
random start times is flown once.
"""

import copy
import dataclasses
import hashlib
import itertools
import math
from pathlib import Path

import numpy as np
import yaml
from pydrake.common.yaml import yaml_dump_typed

from aerobat_drake.aero.wind import GustConfig
from aerobat_drake.config import (
    ConfigError,
    check_choice,
    check_interval,
    check_seed,
    named_file,
    parse_yaml,
    read_yaml_text,
)
from aerobat_drake.robot.regulators import RegulatorFaultConfig
from aerobat_drake.scenario import FIDELITY_PROFILES, Scenario, disturbances_at_trim, load_scenario, with_fidelity
from aerobat_drake.sensing.body_sensor import SensorNoiseConfig
from aerobat_drake.sensing.imu import SensingConfig

DEFAULT_FIDELITY = "fast"
"""The campaigns' fidelity profile unless a campaign file names another: validated against "paper" on the
default free flight, the roll stand and a gust flight (docs/performance.md), twice as many flights per
core-hour."""
SEED_FIELDS = ("disturbances.turbulence.seed", "sensor_noise.seed", "sensing.seed")
"""The scenario's seeded fields, which a campaign's `seeds` set."""
MAX_FLIGHTS = 10_000
"""The most flights a campaign file may ask for (before flights that are the same are merged): about 60
core-hours of 4 s flights. Checked, with every list's and count's length, before any flight's scenario is
built."""
PERTURBATIONS = ("wind", "disturbances", "regulator_faults", "sensor_noise", "model_error", "sensing")
"""The scenario's sections that say what a flight's disturbance was (recorded with every flight)."""


@dataclasses.dataclass(frozen=True)
class Flight:
    """One flight of a campaign."""

    id: str
    """A hash of its scenario."""
    variation: dict
    """The overrides of its case and grid point (dotted path: value)."""
    overrides: dict
    """All its overrides: the variation's, the random draws, the seed fields and the duration."""
    scenario: str
    """Its whole scenario as YAML (what a worker flies)."""
    perturbations: dict
    """Its PERTURBATIONS sections, as plain data."""
    fidelity: str
    """Its fidelity profile (its scenario's `fidelity`)."""


@dataclasses.dataclass(frozen=True)
class Campaign:
    """A loaded campaign: its file and its flights, each validated."""

    path: Path
    flights: list[Flight]


class _CampaignFile:
    """Reads and validates one campaign file; every error names the campaign field and the file."""

    FIELDS = ("base_scenario", "duration", "fidelity", "variations", "seeds")
    VARIATIONS = ("cases", "grid", "random")

    def __init__(self, path: Path):
        self.path = path
        raw = parse_yaml(read_yaml_text(path), f" in {path}")
        self.raw = self._mapping("campaign", {} if raw is None else raw, self.FIELDS)
        self.fidelity = self.raw.get("fidelity", DEFAULT_FIDELITY)
        self.check(check_choice, "campaign.fidelity", self.fidelity, FIDELITY_PROFILES)
        self.base = with_fidelity(self._base_scenario(), self.fidelity)

    def error(self, message: str) -> ConfigError:
        return ConfigError(f"{message} in {self.path}")

    def invalid(self, field: str, value, allowed: str) -> ConfigError:
        return self.error(f"{field} = {value!r} is invalid: {allowed}")

    def check(self, check, field: str, *values) -> None:
        """Runs one of config's `check_*` helpers on the campaign `field`."""
        try:
            check(field, *values)
        except ConfigError as e:
            raise self.error(str(e)) from None

    def _mapping(self, field: str, value, known=None) -> dict:
        if not isinstance(value, dict):
            raise self.invalid(field, value, "must be a mapping")
        for key in value:
            if known is not None and key not in known:
                raise self.error(f"{field}.{key} is not a known field; the fields of {field} are {sorted(known)}")
        return value

    def _base_scenario(self) -> Scenario:
        base = self.raw.get("base_scenario", {})
        if isinstance(base, str):
            filename = named_file("campaign.base_scenario", base, self.path.parent / base, f" in {self.path}")
            try:
                return load_scenario(filename)
            except ConfigError as e:
                raise ConfigError(f"campaign.base_scenario: {e} (the base scenario of {self.path})") from None
        try:
            return load_scenario(data=yaml.safe_dump(self._mapping("campaign.base_scenario", base)))
        except ConfigError as e:
            raise self.error(f"campaign.base_scenario: {e}") from None

    def scenario(self, field: str, overrides: dict) -> Scenario:
        """The base scenario with `overrides` loaded over it; a problem is reported as one of campaign `field`."""
        try:
            return load_scenario(data=yaml.safe_dump(_nested(overrides)), defaults=self.base)
        except ConfigError as e:
            raise self.error(f"{field}: {e}") from None

    def duration(self) -> dict:
        if "duration" not in self.raw:
            return {}
        duration = self.raw["duration"]
        self.scenario("campaign.duration", {"duration": duration})
        return {"duration": duration}

    def cases(self, variations: dict) -> list[dict]:
        cases = variations.get("cases", [{}])
        if not isinstance(cases, list) or not 1 <= len(cases) <= MAX_FLIGHTS:
            raise self.invalid("campaign.variations.cases", cases,
                               f"must be a list of 1 to {MAX_FLIGHTS} mappings")
        for i, case in enumerate(cases):
            self._mapping(f"campaign.variations.cases[{i}]", case)
            self.scenario(f"campaign.variations.cases[{i}]", case)
        return cases

    def grid(self, variations: dict) -> list[dict]:
        grid = self._mapping("campaign.variations.grid", variations.get("grid", {}))
        for path, values in grid.items():
            field = f"campaign.variations.grid.{path}"
            if not isinstance(values, list) or not 1 <= len(values) <= MAX_FLIGHTS:
                raise self.invalid(field, values, f"must be a list of 1 to {MAX_FLIGHTS} values")
        points = math.prod(len(values) for values in grid.values())
        if points > MAX_FLIGHTS:
            raise self.invalid("campaign.variations.grid", grid, f"has {points} points, more than {MAX_FLIGHTS} flights")
        for path, values in grid.items():
            for j, value in enumerate(values):
                self.scenario(f"campaign.variations.grid.{path}[{j}]", {path: value})
        return [dict(zip(grid, point)) for point in itertools.product(*grid.values())]

    def random(self, variations: dict) -> list[dict]:
        if "random" not in variations:
            return [{}]
        random = self._mapping("campaign.variations.random", variations["random"], ("samples", "seed", "fields"))
        samples, seed = random.get("samples"), random.get("seed", 0)
        if isinstance(samples, bool) or not isinstance(samples, int) or not 1 <= samples <= MAX_FLIGHTS:
            raise self.invalid("campaign.variations.random.samples", samples, f"must be an integer in [1, {MAX_FLIGHTS}]")
        self.check(check_seed, "campaign.variations.random.seed", seed)
        fields = self._mapping("campaign.variations.random.fields", random.get("fields"))
        if not fields:
            raise self.invalid("campaign.variations.random.fields", fields, "must name at least one field")
        for path, spec in fields.items():
            field = f"campaign.variations.random.fields.{path}"
            self._mapping(field, spec, ("uniform", "choice"))
            if len(spec) != 1:
                raise self.invalid(field, spec, "must be {uniform: [min, max]} or {choice: [values]}")
            if "uniform" in spec:
                bounds = spec["uniform"]
                if not (isinstance(bounds, list) and len(bounds) == 2
                        and all(isinstance(b, (int, float)) and not isinstance(b, bool) for b in bounds)):
                    raise self.invalid(f"{field}.uniform", bounds, "must be [min, max]")
                self.check(check_interval, f"{field}.uniform", bounds)
                options = bounds
            else:
                options = spec["choice"]
                if not isinstance(options, list) or not 1 <= len(options) <= MAX_FLIGHTS:
                    raise self.invalid(f"{field}.choice", options, f"must be a list of 1 to {MAX_FLIGHTS} values")
            for value in options:
                self.scenario(field, {path: value})
        rng = np.random.default_rng(seed)
        draws = []
        for _ in range(samples):
            draw = {}
            for path, spec in fields.items():
                if "uniform" in spec:
                    draw[path] = float(rng.uniform(*spec["uniform"]))
                else:
                    draw[path] = spec["choice"][int(rng.integers(len(spec["choice"])))]
            draws.append(draw)
        return draws

    def seeds(self) -> list[dict]:
        if "seeds" not in self.raw:
            return [{}]
        seeds = self.raw["seeds"]
        if isinstance(seeds, int) and not isinstance(seeds, bool) and 1 <= seeds <= MAX_FLIGHTS:
            seeds = list(range(seeds))
        elif not (isinstance(seeds, list) and 1 <= len(seeds) <= MAX_FLIGHTS
                  and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds)
                  and len(set(seeds)) == len(seeds)):
            raise self.invalid("campaign.seeds", seeds, f"must be a count in [1, {MAX_FLIGHTS}] or a list of 1 to "
                               f"{MAX_FLIGHTS} distinct integers >= 0")
        overrides = [{field: seed for field in SEED_FIELDS} for seed in seeds]
        for i, override in enumerate(overrides):
            self.scenario(f"campaign.seeds[{i}]", override)
        return overrides

    def flights(self) -> list[Flight]:
        variations = self._mapping("campaign.variations", self.raw.get("variations", {}), self.VARIATIONS)
        duration, seeds = self.duration(), self.seeds()
        cases, grid, random = self.cases(variations), self.grid(variations), self.random(variations)
        count = len(cases) * len(grid) * len(random) * len(seeds)
        if count > MAX_FLIGHTS:
            raise self.error(f"campaign.variations and campaign.seeds ask for {count} flights, more than {MAX_FLIGHTS}")
        sources = {"campaign.duration": [duration], "campaign.variations.cases": cases,
                   "campaign.variations.grid": grid, "campaign.variations.random": random, "campaign.seeds": seeds}
        owner = {}
        for source, overrides in sources.items():
            for path in dict.fromkeys(path for override in overrides for path in override):
                if path in owner:
                    raise self.error(f"{source} and {owner[path]} both set {path}")
                owner[path] = source
        flights = {}
        for case, point, draw, seed in itertools.product(cases, grid, random, seeds):
            variation = {**case, **point}
            overrides = {**duration, **variation, **draw, **seed}
            scenario = _without_settings_of_what_is_off(
                self.scenario(f"campaign.variations (the flight with {overrides})", overrides))
            text = yaml_dump_typed(scenario)
            flight_id = hashlib.sha256(text.encode()).hexdigest()[:16]
            perturbations = {name: _plain(getattr(scenario, name)) for name in PERTURBATIONS}
            flights.setdefault(flight_id, Flight(flight_id, variation, overrides, text, perturbations,
                                                 scenario.fidelity))
        return list(flights.values())


def _without_settings_of_what_is_off(scenario: Scenario) -> Scenario:
    """The scenario with the settings of its perturbations that are off reset to their defaults."""
    disturbances = scenario.disturbances
    if disturbances.gust.amplitude == 0:
        disturbances.gust = GustConfig()
    if not disturbances.turbulence.enabled:
        disturbances.turbulence = disturbances_at_trim().turbulence
    noise = scenario.sensor_noise
    if not noise.enabled:
        scenario.sensor_noise = SensorNoiseConfig()
    elif noise.attitude_std == noise.rate_std == 0:
        noise.seed = 0  # a bias alone: no noise to seed
    if not scenario.sensing.enabled:
        scenario.sensing = SensingConfig()
    if not scenario.regulator_faults.stuck_regulator:
        scenario.regulator_faults = RegulatorFaultConfig(natural_frequencies=scenario.regulator_faults.natural_frequencies)
    return scenario


def _plain(value):
    return dataclasses.asdict(value) if dataclasses.is_dataclass(value) else value


def _nested(overrides: dict) -> dict:
    """The overrides {dotted path: value} as the nested mapping of scenario YAML that sets them.

    Raises:
        ConfigError: two overrides that overlap (one names a field inside the other's value).
    """
    data: dict = {}
    for path, value in overrides.items():
        *sections, name = path.split(".")
        node = data
        for k, section in enumerate(sections):
            node = node.setdefault(section, {})
            if not isinstance(node, dict):
                raise ConfigError(f"scenario.{'.'.join(sections[:k + 1])} is set whole, so {path} cannot be set too")
        if name in node:
            raise ConfigError(f"scenario.{path} is set whole and field by field")
        node[name] = copy.deepcopy(value)
    return data


def load_campaign(path: str | Path) -> Campaign:
    """Reads a campaign file and builds and validates every flight's scenario (module docstring).

    Raises:
        ConfigError: naming the campaign field and the file (and the scenario field, if it is one).
    """
    path = Path(path)
    return Campaign(path, _CampaignFile(path).flights())


