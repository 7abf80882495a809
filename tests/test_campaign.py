"""The campaign runner: a campaign file's flights (the product of its variations), a two-flight campaign on a
local Dask cluster end to end, an interrupted campaign resumed without flying its finished flights again, a
failing flight recorded while the campaign goes on, a diverging flight recorded as such, and a worker process
killed during a flight: the flight flown again on another worker, or (when Dask gives up on it) recorded as
lost and flown when the campaign is resumed. (Bad campaign
files, rejected before any flight starts, are in test_cli.py.)"""

import csv
import dataclasses
import json
import os
import signal
import threading
import time
from pathlib import Path

import dask
import pytest
from pydrake.common.yaml import yaml_dump_typed

import aerobat_drake.studies.campaign as campaign_module
from aerobat_drake.diagram import SimulationDiverged
from aerobat_drake.io import write_json_atomically
from aerobat_drake.scenario import Scenario, load_scenario
from aerobat_drake.studies.campaign import flight_file, fly, run_campaign
from aerobat_drake.studies.campaign_file import SEED_FIELDS, load_campaign
from aerobat_drake.studies.cluster import campaign_client

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "campaigns" / "smoke.yaml"


def is_png(path) -> bool:
    return path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def records(out):
    return [json.loads(path.read_text()) for path in sorted((out / "flights").glob("*.json"))]


def test_a_campaign_is_the_product_of_its_cases_grid_random_samples_and_seeds(tmp_path):
    path = tmp_path / "campaign.yaml"
    path.write_text("""
base_scenario: {sensor_noise: {attitude_std: 0.01}}
duration: 0.5
variations:
  cases:
    - {}
    - {regulator_faults.stuck_regulator: left_l3b}
  grid:
    disturbances.gust.amplitude: [0.0, 0.25, 0.5, 1.0]
  random:
    samples: 2
    seed: 4
    fields:
      disturbances.gust.start: {uniform: [0.1, 0.3]}
seeds: [3, 8]
""")
    flights = load_campaign(path).flights
    # Without a gust its start makes no difference: each case's calm flight is flown once per seed.
    assert len(flights) == 2 * (3 * 2 + 1) * 2
    assert len({flight.id for flight in flights}) == len(flights)
    assert [flight.id for flight in load_campaign(path).flights] == [flight.id for flight in flights]  # stable
    starts = sorted({flight.overrides["disturbances.gust.start"] for flight in flights})
    assert len(starts) == 2 and all(0.1 <= start <= 0.3 for start in starts)  # the same draws for every variation
    assert len({json.dumps(flight.variation) for flight in flights}) == 2 * 4
    for flight in flights:
        scenario = load_scenario(data=flight.scenario)
        assert scenario.duration == 0.5 and scenario.sensor_noise.attitude_std == 0.01
        assert scenario.disturbances.gust.amplitude == flight.variation["disturbances.gust.amplitude"]
        assert scenario.regulator_faults.stuck_regulator == flight.variation.get("regulator_faults.stuck_regulator", "")
        assert scenario.sensor_noise.seed in (3, 8)
        assert {flight.overrides[field] for field in SEED_FIELDS} == {scenario.sensor_noise.seed}
        assert flight.perturbations["disturbances"]["gust"] == dataclasses.asdict(scenario.disturbances.gust)
        if scenario.disturbances.gust.amplitude > 0:
            assert scenario.disturbances.gust.start == flight.overrides["disturbances.gust.start"]


@pytest.fixture(scope="module")
def client():
    with campaign_client(workers=2) as client:
        yield client


def test_a_two_flight_campaign_runs_on_a_local_cluster(client, tmp_path):
    campaign = load_campaign(SMOKE)
    summary = run_campaign(campaign, tmp_path, client, progress=False)

    by_amplitude = {r["overrides"]["disturbances.gust.amplitude"]: r for r in records(tmp_path)}
    assert sorted(by_amplitude) == [0.0, 0.5]
    for amplitude, record in by_amplitude.items():
        assert record["status"] == "ok", record["error"]
        assert record["metrics"]["duration_s"] == pytest.approx(0.3)
        assert record["perturbations"]["disturbances"]["gust"]["amplitude"] == amplitude
        assert load_scenario(data=record["scenario"]).disturbances.gust.amplitude == amplitude
    # The lateral gust (0.5 m/s along y_W for 0.2 s) rolls the robot; without it the symmetric flight does not.
    assert by_amplitude[0.0]["metrics"]["max_abs_roll_deg"] < 0.01
    assert by_amplitude[0.5]["metrics"]["max_abs_roll_deg"] > 0.5

    with open(tmp_path / "flights.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert sorted(row["id"] for row in rows) == sorted(flight.id for flight in campaign.flights)
    assert {row["disturbances.gust.amplitude"] for row in rows} == {"0.0", "0.5"}
    assert summary == json.loads((tmp_path / "summary.json").read_text())
    assert (summary["flights"], summary["finished"], summary["errors"], summary["diverged"]) == (2, 2, 0, 0)
    assert [v["flights"] for v in summary["variations"]] == [1, 1]
    # 0.3 s flights end before the bank's window 1.3–3.8 s: the roll criteria cannot judge them, and the
    # summary says so instead of a share of 0.
    assert summary["roll_criteria_share"] is None and summary["reached_roll_window"] == 0
    markdown = (tmp_path / "summary.md").read_text()
    assert "amplitude = 0.5" in markdown and "none of them reaches the end of the roll criteria's window" in markdown
    assert is_png(tmp_path / "success_per_variation.png")


def test_an_interrupted_campaign_resumes_without_flying_its_finished_flights_again(client, tmp_path, monkeypatch):
    campaign = load_campaign(SMOKE)

    def write_then_interrupt(path, data):  # Ctrl-C the moment the first flight is on disk
        write_json_atomically(path, data)
        if path.parent.name == "flights":
            raise KeyboardInterrupt

    monkeypatch.setattr(campaign_module, "write_json_atomically", write_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        run_campaign(campaign, tmp_path, client, progress=False)
    monkeypatch.undo()
    (finished,) = (tmp_path / "flights").glob("*.json")
    assert json.loads((tmp_path / "summary.json").read_text())["finished"] == 1  # the summary of what finished
    before = finished.stat()

    summary = run_campaign(campaign, tmp_path, client, progress=False)
    assert summary["finished"] == 2 and all(flight_file(tmp_path, f).exists() for f in campaign.flights)
    after = finished.stat()
    assert (after.st_ino, after.st_mtime_ns) == (before.st_ino, before.st_mtime_ns)  # not flown or written again


def test_a_failing_flight_is_recorded_and_the_campaign_goes_on(client, tmp_path):
    path = tmp_path / "failing.yaml"
    path.write_text(f"""
base_scenario: {SMOKE.parent / '../scenarios/banking_turn.yaml'}
duration: 0.2
variations:
  cases:
    - {{}}
    - {{initial.wagner_states: [0.0]}}   # a valid scenario that fails when its state is set
""")
    campaign = load_campaign(path)
    summary = run_campaign(campaign, tmp_path / "out", client, progress=False)

    ok, failed = sorted(records(tmp_path / "out"), key=lambda r: "initial.wagner_states" in r["overrides"])
    assert ok["status"] == "ok" and ok["metrics"]["duration_s"] == pytest.approx(0.2)
    assert failed["status"] == "error" and failed["metrics"] is None and not failed["success"]
    assert "ConfigError: scenario.initial.wagner_states has 1 entries" in failed["error"]
    assert "Traceback" in failed["traceback"]
    assert (summary["finished"], summary["errors"]) == (2, 1)
    with open(tmp_path / "out" / "flights.csv", newline="") as f:
        assert sorted(row["status"] for row in csv.DictReader(f)) == ["error", "ok"]


def test_a_diverging_flight_is_recorded_as_diverged(monkeypatch):
    def diverge(handles, *args, **kwargs):
        raise SimulationDiverged("the state of system 'aero' became non-finite by t = 0.0500 s")

    monkeypatch.setattr(campaign_module, "simulate", diverge)
    result = fly(yaml_dump_typed(Scenario(duration=0.1)))
    assert result["status"] == "diverged"
    assert result["error"] == "SimulationDiverged: the state of system 'aero' became non-finite by t = 0.0500 s"
    assert "SimulationDiverged" in result["traceback"]


def kill_a_worker_during_a_flight(client, killed: list, running_s: float = 0.5) -> threading.Thread:
    """Starts a thread that waits until a worker has run a flight for `running_s`, then kills the worker's
    process (SIGKILL: no word to the scheduler, as a crash or the out-of-memory killer) and appends the
    flight's task key to `killed`."""
    def executing(dask_worker):
        return os.getpid(), sorted(str(ts.key) for ts in dask_worker.state.executing)

    def kill():
        seen = {}
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline:
            for pid, keys in client.run(executing).values():
                for key in keys:
                    if time.monotonic() - seen.setdefault(key, time.monotonic()) >= running_s:
                        os.kill(pid, signal.SIGKILL)
                        killed.append(key)
                        return
            time.sleep(0.05)

    thread = threading.Thread(target=kill, daemon=True)
    thread.start()
    return thread


def test_a_flight_whose_worker_is_killed_is_flown_again_and_the_summary_says_so(client, tmp_path):
    campaign = load_campaign(SMOKE)
    killed = []
    killer = kill_a_worker_during_a_flight(client, killed)
    summary = run_campaign(campaign, tmp_path, client, progress=False)
    killer.join(timeout=10)
    assert len(killed) == 1

    (retried,) = [r for r in records(tmp_path) if r["worker_deaths"]]
    assert retried["status"] == "ok" and retried["worker_deaths"] == 1
    assert retried["metrics"]["duration_s"] == pytest.approx(0.3)  # flown to its end on another worker
    assert (summary["finished"], summary["errors"], summary["lost"], summary["retried"]) == (2, 0, 0, 1)
    assert summary["retried_flights"] == [retried["id"]] and summary["lost_flights"] == []
    assert f"1 flown again on another worker after theirs died, and finished ({retried['id']})" in \
        (tmp_path / "summary.md").read_text()
    with open(tmp_path / "flights.csv", newline="") as f:
        assert sorted(row["worker_deaths"] for row in csv.DictReader(f)) == ["0", "1"]


def test_a_flight_whose_workers_all_die_is_recorded_as_lost_and_flown_on_resume(tmp_path):
    campaign = load_campaign(SMOKE)
    killed = []
    # Dask's scheduler then gives up on a flight at its first worker's death (by default, at the fourth).
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}), campaign_client(workers=2) as client:
        killer = kill_a_worker_during_a_flight(client, killed)
        summary = run_campaign(campaign, tmp_path, client, progress=False)
        killer.join(timeout=10)
        assert len(killed) == 1
        (lost,) = [r for r in records(tmp_path) if r["status"] == "lost"]
        assert lost["worker_deaths"] == 1 and lost["metrics"] is None and not lost["success"]
        assert lost["error"].startswith("KilledWorker: Attempted to run task") and killed[0] in lost["error"]
        assert (summary["flights"], summary["finished"], summary["lost"], summary["retried"]) == (2, 1, 1, 0)
        assert summary["lost_flights"] == [lost["id"]]
        assert "1 lost: their workers died every time Dask gave them out" in (tmp_path / "summary.md").read_text()
        (finished,) = [flight_file(tmp_path, f) for f in campaign.flights if f.id != lost["id"]]
        before = finished.stat()

        summary = run_campaign(campaign, tmp_path, client, progress=False)  # resumed: the lost flight flies
    assert (summary["finished"], summary["lost"], summary["lost_flights"]) == (2, 0, [])
    assert json.loads(flight_file(tmp_path, next(f for f in campaign.flights if f.id == lost["id"])).read_text())[
        "status"] == "ok"
    assert finished.stat().st_mtime_ns == before.st_mtime_ns  # the finished flight was not flown again
