"""The benchmark CLI end to end on tiny settings: the JSON report holds every figure as a finite number and
the table prints it (no timing assertions: speed is reported, not tested)."""

import json
import math

import pytest

from aerobat_drake.studies.benchmark import REPORT_KEYS, benchmark_report, flatten_report, median_over
from aerobat_drake_scripts.benchmark import main


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("benchmark") / "report.json"
    main(["--quick", "--controller-ticks", "2", "--out", str(out)])
    return json.loads(out.read_text())


def test_quick_report_has_every_figure_as_a_finite_number(quick_run, capsys):
    flat = flatten_report(quick_run)
    for key in REPORT_KEYS:
        assert key in flat, f"the report lacks {key}"
        value = flat[key]
        assert isinstance(value, (int, float)) and not isinstance(value, bool), f"{key} = {value!r}"
        assert math.isfinite(value), f"{key} = {value!r}"
    # the closed-loop entries record the durations they ran (quick: shorter than their names)
    assert 0 < quick_run["closed_loop_5s"]["duration_s"] < quick_run["closed_loop_20s"]["duration_s"]
    assert quick_run["closed_loop_collocation_5s"]["scenario"] == "roll_stand"
    assert quick_run["closed_loop_cascade_5s"]["scenario"] == "free_flight_cascade"
    assert set(quick_run["closed_loop_cascade_5s"]["controllers"]) == {"cycle_mpc", "collocation"}
    assert quick_run["settings"]["quick"] is True and quick_run["settings"]["repeats"] == 1


def test_machine_is_recorded(quick_run):
    machine = quick_run["machine"]
    assert isinstance(machine["cores"], int) and machine["cores"] >= 1
    assert machine["cpu_model"] and machine["python"].count(".") == 2
    assert machine["drake"].startswith("1.")


def test_table_prints_every_key(tmp_path, capsys):
    main(["--quick", "--sections", "plant", "aero", "--out", str(tmp_path / "r.json")])
    table = capsys.readouterr().out
    for key in ("machine.cpu_model", "plant.wall_per_sim_s", "aero.forces_fresh_inputs_us", "aero.wall_per_sim_s"):
        assert key in table
    assert json.loads((tmp_path / "r.json").read_text())["plant"]["wall_per_sim_s"] > 0


def test_bad_settings_are_named():
    with pytest.raises(ValueError, match="sections.*'wind'"):
        benchmark_report(quick=True, sections=["wind"])
    with pytest.raises(ValueError, match="repeats = 0"):
        median_over(0, dict)
    with pytest.raises(SystemExit):
        main(["--repeats", "0"])


def test_plant_step_study_flies_each_step_and_the_rolled_start(tmp_path):
    """The plant-step section (not in the default run): one flight per plant step and the noise flight,
    each with the metrics it compares and a finite wall time."""
    from aerobat_drake.studies.benchmark import PLANT_STEP_METRICS, PLANT_STEPS

    report = benchmark_report(quick=True, sections=["plant_step"])
    rows = report["plant_step"]
    assert list(rows) == [f"step_{round(step * 1e6)}us" for step in PLANT_STEPS] + ["step_100us_rolled_start"]
    for row in rows.values():
        assert set(PLANT_STEP_METRICS) <= set(row)
        assert math.isfinite(row["wall_s"]) and row["wall_s"] > 0
        assert row["loop_closure_max_gap_m"] < 1e-3
