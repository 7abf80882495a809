"""Robustness campaigns: many flights of one base scenario under variations, run on a Dask cluster.

The campaign file and its flights are campaign_file.py's (`load_campaign`). `run_campaign` runs the
flights whose results are not yet on disk, each in a worker (`fly`: one scenario in, its metrics or its
error out), and writes into the campaign's folder, each flight the moment it finishes (atomically, on the
client's side, so workers need not share its file system):

    flights/<id>.json   its variation, overrides and disturbances, fidelity profile, scenario, status ("ok",
                        "error", "diverged" or "lost"), metrics, criteria and success, or its error and
                        traceback, and its worker_deaths
    flights.csv         one row per recorded flight
    summary.json, summary.md   flights, failures and the share that meets the roll criteria (and each of
                        the paper's criteria), overall and per variation; the flights flown again after
                        their worker died, and the flights lost
    success_per_variation.png, and roll_rms_vs_gust_amplitude.png if the gust's amplitude varies

A campaign stopped halfway (killed, or Ctrl-C) resumes where it stopped: run it again with the same folder.
A flight that fails or diverges is recorded with its error and the campaign goes on.

A worker that dies during a flight (killed, out of memory, its machine gone) is Dask's to handle: the
scheduler gives the flight to another worker, up to `distributed.scheduler.allowed-failures` times (Dask's
configuration, 3 by default: the client process's for the local cluster, the scheduler's own for a running
one), and then fails it with KilledWorker. A flight flown again after its worker died and finished is
recorded as any other, with its `worker_deaths` (from the scheduler's remove-worker events: the unexpected
deaths of workers that held it, running it or next in their queue) and counted in the summary as "retried";
a flight Dask gave up on is recorded "lost", with the deaths it took, counted as lost and not among the
finished flights, and flown again when the campaign is resumed. Dask's `retries=` of `submit` is not used:
it repeats a task that raises, and `fly` raises nothing (a flight's own error is its result, and the same
on any worker).
"""

import collections
import csv
import json
import sys
import traceback
from pathlib import Path

import numpy as np
from distributed import Client, KilledWorker, as_completed
from threadpoolctl import threadpool_limits
from tqdm import tqdm

from aerobat_drake.diagram import SimulationDiverged, build_diagram, simulate
from aerobat_drake.io import write_json_atomically, write_with
from aerobat_drake.outputs.metrics import (
    FLIGHT_CRITERIA,
    ROLL_CRITERIA,
    ROLL_RMS_ERROR_LIMIT_DEG,
    ROLL_WINDOW_S,
    flight_criteria,
    meets_roll_criteria,
    run_metrics,
)
from aerobat_drake.outputs.plotting import plot_roll_error_against_gust, plot_success_per_variation
from aerobat_drake.scenario import load_scenario
from aerobat_drake.studies.campaign_file import Campaign, Flight

TABLE_METRICS = ("duration_s", "roll_rms_error_deg", "roll_max_abs_error_deg", "max_abs_roll_deg", "max_abs_pitch_deg",
                 "pitch_mean_deg", "pitch_osc_amplitude_deg", "course_change_deg", "regulator_clamps",
                 "loop_closure_max_gap_m", "wall_s")
"""The metrics in flights.csv (with the altitude change and the controller's failures)."""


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
              "perturbations": flight.perturbations, "fidelity": flight.fidelity, "status": result["status"],
              "success": result.get("success", False)}
    for key in ("metrics", "criteria", "error", "traceback"):
        record[key] = result.get(key)
    record["worker_deaths"] = result["worker_deaths"]
    record["scenario"] = flight.scenario
    return record


def _is_flown(out: Path, flight: Flight) -> bool:
    """Whether `flight` has a result in `out` (a lost flight has none)."""
    path = flight_file(out, flight)
    return path.exists() and json.loads(path.read_text())["status"] != "lost"


class _WorkerDeaths:
    """Counts, by task key, the unexpected deaths of workers that held the task (the scheduler's "remove-worker"
    events of its topic "all", received from the moment this is made until `close`)."""

    def __init__(self, client: Client):
        self.client, self.deaths = client, collections.Counter()
        client.subscribe_topic("all", self._event)

    def _event(self, event) -> None:
        _, message = event
        if message.get("action") == "remove-worker" and not message.get("expected"):
            self.deaths.update(message["processing-tasks"])

    def close(self) -> None:
        self.client.unsubscribe_topic("all")


def run_campaign(campaign: Campaign, out: str | Path, client: Client, progress: bool = True) -> dict:
    """Flies the campaign's flights that have no result in `out` yet (or were lost) on `client`'s cluster,
    writing each result as it arrives, then the tables, summary and plots (also when interrupted: of what
    finished). Returns the summary."""
    out = Path(out)
    pending = [flight for flight in campaign.flights if not _is_flown(out, flight)]
    deaths = _WorkerDeaths(client)
    futures = {client.submit(fly, flight.scenario, pure=False): flight for flight in pending}
    bar = tqdm(total=len(campaign.flights), initial=len(campaign.flights) - len(pending), unit="flight",
               desc="flights", file=sys.stderr, disable=not progress)
    failed = 0
    try:
        for future in as_completed(list(futures)):
            flight = futures.pop(future)
            try:
                result = {**future.result(), "worker_deaths": deaths.deaths[future.key]}
            except KilledWorker as e:  # (its last death's event may come after the error)
                result = {"status": "lost", "error": f"KilledWorker: {e}", "traceback": traceback.format_exc(),
                          "worker_deaths": e.allowed_failures + 1}
            except Exception as e:  # the task could not be run or its result not be read
                result = {"status": "error", "error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc(),
                          "worker_deaths": deaths.deaths[future.key]}
            write_json_atomically(flight_file(out, flight), _record(flight, result))
            failed += result["status"] != "ok"
            bar.set_postfix(failed=failed)
            bar.update()
    finally:
        client.cancel(list(futures))
        deaths.close()
        bar.close()
        summary = write_results(campaign, out)
    return summary


def _records(campaign: Campaign, out: Path) -> list[dict]:
    """The records of the campaign's finished and lost flights, in the campaign's order."""
    return [json.loads(flight_file(out, f).read_text()) for f in campaign.flights if flight_file(out, f).exists()]


def _label(variation: dict, varied: set) -> str:
    """The variation's overrides that differ between the campaign's variations, by their last name ("base
    scenario" for none)."""
    return (", ".join(f"{path.rsplit('.', 1)[-1]} = {value}" for path, value in variation.items() if path in varied)
            or "base scenario")


def _share(count: int, total: int):
    return count / total if total else None


def _group_summary(flights: int, records: list[dict]) -> dict:
    """The counts and shares of a group of flights. The roll criteria's share is None (not 0) when no flight
    that finished reached the end of their window (`reached_roll_window` 0: too short to judge the bank). A
    lost flight is not a finished one: it is counted as lost only."""
    lost = sum(r["status"] == "lost" for r in records)
    records = [r for r in records if r["status"] != "lost"]
    ok = [r for r in records if r["status"] == "ok"]
    errors = sum(r["status"] == "error" for r in records)
    roll_rms = [r["metrics"]["roll_rms_error_deg"] for r in ok if r["metrics"]["roll_rms_error_deg"] is not None]
    reached = sum(r["metrics"]["duration_s"] >= ROLL_WINDOW_S[1] - 1e-3 for r in ok)
    successes = sum(r["success"] for r in records)
    return {
        "flights": flights, "finished": len(records), "errors": errors,
        "diverged": sum(r["status"] == "diverged" for r in records), "lost": lost,
        "retried": sum(r.get("worker_deaths", 0) > 0 for r in records), "reached_roll_window": reached,
        "meet_roll_criteria": successes,
        "roll_criteria_share": _share(successes, len(records)) if reached or len(ok) < len(records) else None,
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
    return {"campaign": str(campaign.path), "fidelity": sorted({flight.fidelity for flight in campaign.flights}),
            "retried_flights": [r["id"] for r in records if r["status"] != "lost" and r.get("worker_deaths", 0) > 0],
            "lost_flights": [r["id"] for r in records if r["status"] == "lost"],
            "success_rule": "meets_roll_criteria: " + "; ".join(
                FLIGHT_CRITERIA[name].description for name in ROLL_CRITERIA),
            "criteria": {name: criterion.description for name, criterion in FLIGHT_CRITERIA.items()},
            **_group_summary(len(campaign.flights), records), "variations": variations}


def _csv_row(record: dict, paths: list[str]) -> dict:
    row = {"id": record["id"], "fidelity": record["fidelity"], "status": record["status"], "success": record["success"]}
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
    row["worker_deaths"] = record.get("worker_deaths", 0)
    row["error"] = record["error"]
    return row


def _worker_deaths_markdown(summary: dict) -> list[str]:
    """The summary's paragraph on the flights whose workers died (none if none did)."""
    if not (summary["retried_flights"] or summary["lost_flights"]):
        return []
    said = []
    if summary["retried_flights"]:
        said.append(f"{summary['retried']} flown again on another worker after theirs died, and finished "
                    f"({', '.join(summary['retried_flights'])})")
    if summary["lost_flights"]:
        said.append(f"{summary['lost']} lost: their workers died every time Dask gave them out "
                    f"({', '.join(summary['lost_flights'])}; run the campaign again to fly them)")
    return ["Workers died during flights: " + "; ".join(said) + ".", ""]


def _summary_markdown(summary: dict) -> str:
    def share(value):
        return "—" if value is None else f"{100 * value:.0f} %"

    def number(value):
        return "—" if value is None else f"{value:.2f}"

    if summary["roll_criteria_share"] is None and summary["finished"]:
        judged = (f"none of them reaches the end of the roll criteria's window ({ROLL_WINDOW_S[0]:g}–"
                  f"{ROLL_WINDOW_S[1]:g} s), so the roll criteria say nothing of them")
    else:
        judged = f"{share(summary['roll_criteria_share'])} meet the roll criteria ({summary['success_rule']})"
    lines = [f"# Campaign {summary['campaign']}", "",
             f"{summary['finished']} of {summary['flights']} flights finished, {summary['errors']} errors, "
             f"{summary['diverged']} diverged; {judged}. Fidelity: {', '.join(summary['fidelity'])}.", "",
             *_worker_deaths_markdown(summary),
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
    columns = ["id", "fidelity", "status", "success", *paths, *(f"meets_{name}" for name in FLIGHT_CRITERIA), *TABLE_METRICS,
               "altitude_change_m", "mpc_failures", "worker_deaths", "error"]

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
