"""Fidelity profiles: a named layer of settings under a scenario's own; campaigns fly the fast one and record
it; the study that validates it reports each profile's speed and its metrics against the paper's."""

import math

import pytest
import yaml

from aerobat_drake.config import ConfigError
from aerobat_drake.scenario import FIDELITY_PROFILES, Scenario, load_scenario, with_fidelity


def flatten(data: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in data.items():
        out.update(flatten(value, f"{prefix}{key}.") if isinstance(value, dict) else {f"{prefix}{key}": value})
    return out


def setting(scenario, path: str):
    value = scenario
    for name in path.split("."):
        value = getattr(value, name)
    return value


def test_the_paper_profile_is_the_code_default_and_every_profile_sets_the_same_fields():
    paths = {name: set(flatten(settings)) for name, settings in FIDELITY_PROFILES.items()}
    assert len({frozenset(p) for p in paths.values()}) == 1
    default = Scenario()
    assert default.fidelity == "paper"
    for path, value in flatten(FIDELITY_PROFILES["paper"]).items():
        assert setting(default, path) == value


@pytest.mark.parametrize("name", FIDELITY_PROFILES)
def test_a_named_profile_is_a_layer_under_the_files_own_settings(name, tmp_path):
    scenario = load_scenario(data=f"fidelity: {name}\n")
    assert scenario.fidelity == name
    for path, value in flatten(FIDELITY_PROFILES[name]).items():
        assert setting(scenario, path) == value
    path = tmp_path / "own_step.yaml"
    path.write_text(f"fidelity: {name}\nplant: {{time_step: 5.0e-5}}\naero: {{update_period: 5.0e-4}}\n")
    own = load_scenario(path)
    assert (own.plant.time_step, own.aero.update_period) == (5e-5, 5e-4)  # the file's values win
    assert own.log_period == FIDELITY_PROFILES[name]["log_period"]


def test_a_profile_over_a_scenario_of_another_replaces_all_its_settings():
    fast = load_scenario(data="fidelity: fast\n")
    paper = with_fidelity(fast, "paper")
    assert yaml.safe_dump(flatten(FIDELITY_PROFILES["paper"])) == yaml.safe_dump(
        {path: setting(paper, path) for path in flatten(FIDELITY_PROFILES["paper"])})
    assert paper.fidelity == "paper" and fast.fidelity == "fast"  # the given scenario is left alone


def test_an_unknown_profile_is_named():
    with pytest.raises(ConfigError, match=r"scenario\.fidelity = 'turbo' is invalid: must be one of"):
        load_scenario(data="fidelity: turbo\n")


def test_campaigns_fly_the_fast_profile_unless_told_and_record_it(tmp_path):
    from aerobat_drake.studies.campaign_file import DEFAULT_FIDELITY, load_campaign

    assert DEFAULT_FIDELITY == "fast"
    path = tmp_path / "campaign.yaml"
    path.write_text("duration: 0.2\nvariations: {cases: [{}, {fidelity: paper}]}\n")
    flights = load_campaign(path).flights
    assert [flight.fidelity for flight in flights] == ["fast", "paper"]
    assert [load_scenario(data=flight.scenario).plant.time_step for flight in flights] == [1.25e-4, 1e-4]
    path.write_text("fidelity: paper\n")
    assert load_campaign(path).flights[0].fidelity == "paper"
    path.write_text("fidelity: turbo\n")
    with pytest.raises(ConfigError, match=r"campaign\.fidelity = 'turbo' is invalid"):
        load_campaign(path)


def test_differences_are_judged_against_each_tolerance():
    from aerobat_drake.studies.fidelity_study import TOLERANCES, differences

    paper = {name: 1.0 for name in TOLERANCES} | {"loop_closure_max_gap_m": 2e-6}
    close = {name: 1.0 + 0.9 * tolerance for name, tolerance in TOLERANCES.items()} | {"loop_closure_max_gap_m": 3e-6}
    assert differences(close, paper)["all_within"]
    far = dict(close, roll_max_abs_error_deg=1.0 + 1.1 * TOLERANCES["roll_max_abs_error_deg"])
    judged = differences(far, paper)
    assert not judged["all_within"] and not judged["within_tolerance"]["roll_max_abs_error_deg"]
    assert not differences(dict(close, loop_closure_max_gap_m=2e-4), paper)["all_within"]


def test_a_course_is_compared_modulo_a_turn():
    """A stand's course sits at ±180° (its heading is fixed, the sign is round-off): 179.99° and −179.99°
    are 0.02° apart, not 359.98°."""
    from aerobat_drake.studies.fidelity_study import TOLERANCES, differences

    paper = {name: 0.0 for name in TOLERANCES} | {"course_change_deg": -179.99, "loop_closure_max_gap_m": 1e-6}
    fast = dict(paper, course_change_deg=179.99)
    judged = differences(fast, paper)
    # abs: the wrap's round-off on numbers of 360, about 1e-13
    assert judged["course_change_deg"] == pytest.approx(-0.02, abs=1e-9) and judged["all_within"]


def test_the_study_reports_each_profiles_speed_and_differences_and_draws_the_sweep(tmp_path):
    """On tiny flights (their metrics mean nothing here): the report's keys, finite speeds, the plot."""
    from aerobat_drake.outputs.plotting import plot_error_against_speed
    from aerobat_drake.studies.fidelity_study import TOLERANCES, compare_profiles, fidelity_sweep

    report = compare_profiles(repeats=1, duration=0.05, flights=("free_flight",))
    assert report["paper"]["wall_per_sim_s"] > 0 and math.isfinite(report["fast"]["speedup_vs_paper"])
    assert set(report["fast"]["metric_differences"]["within_tolerance"]) >= {"roll_rms_error_deg",
                                                                             "loop_closure_max_gap_m"}
    sweep = fidelity_sweep(duration=0.05, sweep=[{"aero": {"update_period": 5e-4}},
                                                 {"plant": {"time_step": 2e-4}, "aero": {"update_period": 1e-3}}])
    assert len(sweep["points"]) == 2 and all(p["speedup_vs_paper"] > 0 for p in sweep["points"])
    plot_error_against_speed(sweep, TOLERANCES, tmp_path / "sweep.png")
    assert (tmp_path / "sweep.png").read_bytes()[:4] == b"\x89PNG"
