"""Robustness campaigns: many flights of one base scenario under variations, run on a Dask cluster.

A campaign file (YAML; every entry optional):

    base_scenario: ../scenarios/banking_turn.yaml  # a scenario file (relative to this file), or a mapping of
                                                   # scenario fields; default: the code's defaults
    duration: 4.0                                  # every flight's scenario.duration, s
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
merged into the base's mapping). A case with a grid point is one *variation*; its random samples and
seeds are repeats of it, and the summary gives, per variation, the share of its flights that meet the
paper's roll criteria (`analysis.meets_roll_criteria`: no tumble, roll RMS error ≤ 3° and max ≤ 8° over
1.3–3.8 s).

`load_campaign` builds and validates every flight's scenario before any flight runs, so a bad campaign
file fails at once with the campaign field named. Each flight's id is a hash of its whole scenario, so a
finished flight is recognised whatever campaign file asks for it again. The settings of a perturbation
that is off (a gust of amplitude zero, noise of zero intensity, no stuck regulator) are reset to their
defaults first, so that flights that differ only there are one flight: a zero-amplitude gust at ten
random start times is flown once.

`run_campaign` runs the flights whose results are not yet on disk, each in a worker (`fly`: one scenario
in, its metrics or its error out), and writes into the campaign's folder, each flight the moment it
finishes (atomically, on the client's side, so workers need not share its file system):

    flights/<id>.json   its variation, overrides and disturbances, scenario, status ("ok", "error" or
                        "diverged"), metrics, criteria and success, or its error and traceback
    flights.csv         one row per finished flight
    summary.json, summary.md   flights, failures and the share that meets the roll criteria (and each of
                        the paper's criteria), overall and per variation
    success_per_variation.png, and roll_rms_vs_gust_amplitude.png if the gust's amplitude varies

A campaign stopped halfway (killed, or Ctrl-C) resumes where it stopped: run it again with the same folder.
A flight that fails or diverges is recorded with its error and the campaign goes on.
"""

import contextlib
import copy
import csv
import dataclasses
import hashlib
import itertools
import json
import os
import sys
import traceback
from pathlib import Path

import numpy as np
import yaml
from distributed import Client, LocalCluster, as_completed
from pydrake.common.yaml import yaml_dump_typed
from threadpoolctl import threadpool_limits
from tqdm import tqdm

from aerobat_drake.analysis import (FLIGHT_CRITERIA, ROLL_CRITERIA, ROLL_RMS_ERROR_LIMIT_DEG, flight_criteria,
                                    meets_roll_criteria, run_metrics)
from aerobat_drake.config import ConfigError, check_interval, check_seed, parse_yaml
from aerobat_drake.diagram import SimulationDiverged, build_diagram, simulate
from aerobat_drake.disturbances import GustConfig, TurbulenceConfig
from aerobat_drake.io import write_json_atomically, write_with
from aerobat_drake.plotting import plot_roll_error_against_gust, plot_success_per_variation
from aerobat_drake.regulators import RegulatorFaultConfig
from aerobat_drake.scenario import Scenario, load_scenario
from aerobat_drake.sensors import SensorNoiseConfig

SEED_FIELDS = ("disturbances.turbulence.seed", "sensor_noise.seed")
"""The scenario's seeded fields, which a campaign's `seeds` set."""
PERTURBATIONS = ("wind", "disturbances", "regulator_faults", "sensor_noise", "model_error")
"""The scenario's sections that say what a flight's disturbance was (recorded with every flight)."""
TABLE_METRICS = ("duration_s", "roll_rms_error_deg", "roll_max_abs_error_deg", "max_abs_roll_deg", "max_abs_pitch_deg",
                 "pitch_mean_deg", "pitch_osc_amplitude_deg", "course_change_deg", "regulator_clamps",
                 "loop_closure_max_gap_m", "wall_s")
"""The metrics in flights.csv (with the altitude change and the controller's failures)."""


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


@dataclasses.dataclass(frozen=True)
class Campaign:
    """A loaded campaign: its file and its flights, each validated."""

    path: Path
    flights: list[Flight]


class _CampaignFile:
    """Reads and validates one campaign file; every error names the campaign field and the file."""

    FIELDS = ("base_scenario", "duration", "variations", "seeds")
    VARIATIONS = ("cases", "grid", "random")

    def __init__(self, path: Path):
        self.path = path
        raw = parse_yaml(path.read_text(), f" in {path}")
        self.raw = self._mapping("campaign", {} if raw is None else raw, self.FIELDS)
        self.base = self._base_scenario()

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

    def _base_scenario(self) -> dict:
        base = self.raw.get("base_scenario", {})
        if isinstance(base, str):
            filename = self.path.parent / base
            try:
                load_scenario(filename)
            except ConfigError as e:
                raise ConfigError(f"campaign.base_scenario: {e} (the base scenario of {self.path})") from None
            except FileNotFoundError:
                raise self.invalid("campaign.base_scenario", base, f"{filename} does not exist") from None
            base = parse_yaml(filename.read_text()) or {}
        return copy.deepcopy(self._mapping("campaign.base_scenario", base))

    def scenario(self, field: str, overrides: dict) -> Scenario:
        """The base scenario with `overrides`; a problem is reported as one of campaign `field`."""
        data = copy.deepcopy(self.base)
        try:
            for path, value in overrides.items():
                _set_field(data, path, value)
            return load_scenario(data=yaml.safe_dump(data))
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
        if not isinstance(cases, list) or not cases:
            raise self.invalid("campaign.variations.cases", cases, "must be a non-empty list of mappings")
        for i, case in enumerate(cases):
            self._mapping(f"campaign.variations.cases[{i}]", case)
            self.scenario(f"campaign.variations.cases[{i}]", case)
        return cases

    def grid(self, variations: dict) -> list[dict]:
        grid = self._mapping("campaign.variations.grid", variations.get("grid", {}))
        for path, values in grid.items():
            field = f"campaign.variations.grid.{path}"
            if not isinstance(values, list) or not values:
                raise self.invalid(field, values, "must be a non-empty list of values")
            for j, value in enumerate(values):
                self.scenario(f"{field}[{j}]", {path: value})
        return [dict(zip(grid, point)) for point in itertools.product(*grid.values())]

    def random(self, variations: dict) -> list[dict]:
        if "random" not in variations:
            return [{}]
        random = self._mapping("campaign.variations.random", variations["random"], ("samples", "seed", "fields"))
        samples, seed = random.get("samples"), random.get("seed", 0)
        if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
            raise self.invalid("campaign.variations.random.samples", samples, "must be an integer >= 1")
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
                self.check(check_interval, f"{field}.uniform", *bounds)
                options = bounds
            else:
                options = spec["choice"]
                if not isinstance(options, list) or not options:
                    raise self.invalid(f"{field}.choice", options, "must be a non-empty list of values")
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
        if isinstance(seeds, int) and not isinstance(seeds, bool) and seeds >= 1:
            seeds = list(range(seeds))
        elif not (isinstance(seeds, list) and seeds and len(set(seeds)) == len(seeds)
                  and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds)):
            raise self.invalid("campaign.seeds", seeds, "must be a count >= 1 or a list of distinct integers >= 0")
        overrides = [{field: seed for field in SEED_FIELDS} for seed in seeds]
        for i, override in enumerate(overrides):
            self.scenario(f"campaign.seeds[{i}]", override)
        return overrides

    def flights(self) -> list[Flight]:
        variations = self._mapping("campaign.variations", self.raw.get("variations", {}), self.VARIATIONS)
        duration, seeds = self.duration(), self.seeds()
        cases, grid, random = self.cases(variations), self.grid(variations), self.random(variations)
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
            flights.setdefault(flight_id, Flight(flight_id, variation, overrides, text, perturbations))
        return list(flights.values())


def _without_settings_of_what_is_off(scenario: Scenario) -> Scenario:
    """The scenario with the settings of its perturbations that are off reset to their defaults."""
    disturbances = scenario.disturbances
    if disturbances.gust.amplitude == 0:
        disturbances.gust = GustConfig()
    if not disturbances.turbulence.enabled:
        disturbances.turbulence = TurbulenceConfig()
    noise = scenario.sensor_noise
    if not noise.enabled:
        scenario.sensor_noise = SensorNoiseConfig()
    elif noise.attitude_std == noise.rate_std == 0:
        noise.seed = 0  # a bias alone: no noise to seed
    if not scenario.regulator_faults.stuck_regulator:
        scenario.regulator_faults = RegulatorFaultConfig(natural_frequencies=scenario.regulator_faults.natural_frequencies)
    return scenario


def _plain(value):
    return dataclasses.asdict(value) if dataclasses.is_dataclass(value) else value


def _set_field(data: dict, path: str, value) -> None:
    """Sets the scenario field at dotted `path` in the scenario's YAML data (merging a mapping into one)."""
    *sections, name = path.split(".")
    node = data
    for k, section in enumerate(sections):
        if node.get(section) is None:
            node[section] = {}
        node = node[section]
        if not isinstance(node, dict):
            raise ConfigError(f"scenario.{'.'.join(sections[:k + 1])} has no fields, so {path} names none")
    if isinstance(value, dict) and isinstance(node.get(name), dict):
        for key, item in value.items():
            _set_field(node[name], key, item)
    else:
        node[name] = copy.deepcopy(value)


def load_campaign(path: str | Path) -> Campaign:
    """Reads a campaign file and builds and validates every flight's scenario (module docstring).

    Raises:
        ConfigError: naming the campaign field and the file (and the scenario field, if it is one).
    """
    path = Path(path)
    return Campaign(path, _CampaignFile(path).flights())


def fly(scenario_yaml: str) -> dict:
    """Flies one scenario (YAML) and returns {"status": "ok", "metrics", "criteria", "success"}, or, if it
    fails, {"status": "error" or "diverged" (SimulationDiverged), "error", "traceback"}. Runs in a worker, one
    thread for numerical libraries."""
    with threadpool_limits(1):
        try:
            handles = build_diagram(load_scenario(data=scenario_yaml))
            _, metrics = run_metrics(handles, simulate(handles))
        except Exception as e:
            return {"status": "diverged" if isinstance(e, SimulationDiverged) else "error",
                    "error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc()}
    return {"status": "ok", "metrics": metrics, "criteria": flight_criteria(metrics),
            "success": meets_roll_criteria(metrics)}


def flight_file(out: Path, flight: Flight) -> Path:
    return Path(out) / "flights" / f"{flight.id}.json"


def _record(flight: Flight, result: dict) -> dict:
    record = {"id": flight.id, "variation": flight.variation, "overrides": flight.overrides,
              "perturbations": flight.perturbations, "status": result["status"], "success": result.get("success", False)}
    for key in ("metrics", "criteria", "error", "traceback"):
        record[key] = result.get(key)
    record["scenario"] = flight.scenario
    return record


@contextlib.contextmanager
def campaign_client(scheduler: str | None = None, workers: int | None = None):
    """A Dask client: of the scheduler at `scheduler` (an address), or of a LocalCluster on this machine with
    `workers` worker processes (default: one per core) of one thread each. Closed (with the cluster) on exit."""
    if scheduler is not None:
        with Client(scheduler) as client:
            yield client
        return
    with LocalCluster(n_workers=workers or os.cpu_count(), threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        yield client


def run_campaign(campaign: Campaign, out: str | Path, client: Client, progress: bool = True) -> dict:
    """Flies the campaign's flights that have no result in `out` yet on `client`'s cluster, writing each
    result as it arrives, then the tables, summary and plots (also when interrupted: of what finished).
    Returns the summary."""
    out = Path(out)
    pending = [flight for flight in campaign.flights if not flight_file(out, flight).exists()]
    futures = {client.submit(fly, flight.scenario, pure=False): flight for flight in pending}
    bar = tqdm(total=len(campaign.flights), initial=len(campaign.flights) - len(pending), unit="flight",
               desc="flights", file=sys.stderr, disable=not progress)
    failed = 0
    try:
        for future in as_completed(list(futures)):
            flight = futures.pop(future)
            try:
                result = future.result()
            except Exception as e:  # the worker itself failed (e.g. it died)
                result = {"status": "error", "error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc()}
            write_json_atomically(flight_file(out, flight), _record(flight, result))
            failed += result["status"] != "ok"
            bar.set_postfix(failed=failed)
            bar.update()
    finally:
        client.cancel(list(futures))
        bar.close()
        summary = write_results(campaign, out)
    return summary


def _records(campaign: Campaign, out: Path) -> list[dict]:
    """The records of the campaign's finished flights, in the campaign's order."""
    return [json.loads(flight_file(out, f).read_text()) for f in campaign.flights if flight_file(out, f).exists()]


def _label(variation: dict, varied: set) -> str:
    """The variation's overrides that differ between the campaign's variations, by their last name."""
    return ", ".join(f"{path.rsplit('.', 1)[-1]} = {value}" for path, value in variation.items() if path in varied) or "all"


def _share(count: int, total: int):
    return count / total if total else None


def _group_summary(flights: int, records: list[dict]) -> dict:
    ok = [r for r in records if r["status"] == "ok"]
    errors = sum(r["status"] == "error" for r in records)
    roll_rms = [r["metrics"]["roll_rms_error_deg"] for r in ok if r["metrics"]["roll_rms_error_deg"] is not None]
    successes = sum(r["success"] for r in records)
    return {
        "flights": flights, "finished": len(records), "errors": errors,
        "diverged": sum(r["status"] == "diverged" for r in records),
        "meet_roll_criteria": successes, "roll_criteria_share": _share(successes, len(records)),
        "criteria_share": {name: _share(sum(bool(r["criteria"] and r["criteria"][name]) for r in records), len(records))
                           for name in FLIGHT_CRITERIA},
        "roll_rms_error_deg_mean": float(np.mean(roll_rms)) if roll_rms else None,
        "roll_rms_error_deg_max": float(np.max(roll_rms)) if roll_rms else None,
    }


def summarise(campaign: Campaign, records: list[dict]) -> dict:
    """The summary (module docstring): overall and per variation, shares among the finished flights (a
    failed flight meets no criterion)."""
    keys = [json.dumps(flight.variation, sort_keys=True) for flight in campaign.flights]
    distinct = [json.loads(key) for key in dict.fromkeys(keys)]
    varied = {path for variation in distinct for path in variation
              if len({json.dumps(v.get(path)) for v in distinct}) > 1}
    variations = []
    for key, variation in zip(dict.fromkeys(keys), distinct):
        group = [r for r in records if json.dumps(r["variation"], sort_keys=True) == key]
        variations.append({"variation": variation, "label": _label(variation, varied),
                           **_group_summary(keys.count(key), group)})
    return {"campaign": str(campaign.path), "success_rule": "meets_roll_criteria: " + "; ".join(
                FLIGHT_CRITERIA[name].description for name in ROLL_CRITERIA),
            "criteria": {name: criterion.description for name, criterion in FLIGHT_CRITERIA.items()},
            **_group_summary(len(campaign.flights), records), "variations": variations}


def _csv_row(record: dict, paths: list[str]) -> dict:
    row = {"id": record["id"], "status": record["status"], "success": record["success"]}
    for path in paths:
        value = record["overrides"].get(path)
        row[path] = json.dumps(value) if isinstance(value, (list, dict)) else value
    metrics = record["metrics"] or {}
    for name in FLIGHT_CRITERIA:
        row[f"meets_{name}"] = record["criteria"][name] if record["criteria"] else None
    for name in TABLE_METRICS:
        row[name] = metrics.get(name)
    row["altitude_change_m"] = metrics["displacement_m"][2] if metrics else None
    row["mpc_failures"] = metrics["mpc"]["failures"] if metrics else None
    row["error"] = record["error"]
    return row


def _summary_markdown(summary: dict) -> str:
    def share(value):
        return "—" if value is None else f"{100 * value:.0f} %"

    def number(value):
        return "—" if value is None else f"{value:.2f}"

    lines = [f"# Campaign {summary['campaign']}", "",
             f"{summary['finished']} of {summary['flights']} flights finished, {summary['errors']} errors, "
             f"{summary['diverged']} diverged; {share(summary['roll_criteria_share'])} meet the roll criteria "
             f"({summary['success_rule']}).", "",
             "| variation | flights | finished | failed | meet roll criteria | roll RMS error mean / max, deg |",
             "|---|---|---|---|---|---|"]
    for v in summary["variations"]:
        lines.append(f"| {v['label']} | {v['flights']} | {v['finished']} | {v['errors'] + v['diverged']} | "
                     f"{share(v['roll_criteria_share'])} | {number(v['roll_rms_error_deg_mean'])} / "
                     f"{number(v['roll_rms_error_deg_max'])} |")
    return "\n".join(lines) + "\n"


def write_results(campaign: Campaign, out: str | Path) -> dict:
    """Writes flights.csv, summary.json, summary.md and the plots from the finished flights' records in
    `out`; returns the summary."""
    out = Path(out)
    records = _records(campaign, out)
    paths = list(dict.fromkeys(path for flight in campaign.flights for path in flight.overrides))
    rows = [_csv_row(record, paths) for record in records]
    columns = ["id", "status", "success", *paths, *(f"meets_{name}" for name in FLIGHT_CRITERIA), *TABLE_METRICS,
               "altitude_change_m", "mpc_failures", "error"]

    def write_csv(temporary):
        with open(temporary, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=columns)
            writer.writeheader()
            writer.writerows(rows)

    write_with(out / "flights.csv", write_csv)
    summary = summarise(campaign, records)
    write_json_atomically(out / "summary.json", summary)
    write_with(out / "summary.md", lambda temporary: Path(temporary).write_text(_summary_markdown(summary)))
    plot_success_per_variation([v["label"] for v in summary["variations"]],
                               [v["roll_criteria_share"] for v in summary["variations"]],
                               [v["finished"] for v in summary["variations"]], out / "success_per_variation.png")
    gusts = [(r["perturbations"]["disturbances"]["gust"]["amplitude"], r["metrics"]["roll_rms_error_deg"])
             for r in records if r["status"] == "ok" and r["metrics"]["roll_rms_error_deg"] is not None]
    if len({amplitude for amplitude, _ in gusts}) > 1:
        plot_roll_error_against_gust(*zip(*gusts), ROLL_RMS_ERROR_LIMIT_DEG, out / "roll_rms_vs_gust_amplitude.png")
    return summary
