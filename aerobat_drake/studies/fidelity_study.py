"""The fidelity study behind `aerobat-benchmark --sections profiles`: each profile's speed and its metrics
against the paper's, and the error against the speed over Σ_Aero's update period and the plant's step.

`compare_profiles` flies STUDY_FLIGHTS under each of FIDELITY_PROFILES in one process, the profiles in turn
(so that their wall times share the machine's state), and reports `profiles.<name>.wall_per_sim_s` (the
default free flight's), `profiles.fast.speedup_vs_paper` and `profiles.fast.metric_differences` (fast
minus paper, and whether each is within its TOLERANCES), and the same per flight.
`fidelity_sweep` flies the default free flight at each setting of SWEEP (the paper's flight timed before
and after every point, as the benchmark's closed loops time the plant alone) and returns each point's
speed-up and metric differences (plotting.plot_error_against_speed draws them).
"""

from __future__ import annotations

import statistics

from aerobat_drake.scenario import FIDELITY_PROFILES

TOLERANCES = {"roll_rms_error_deg": 0.2, "roll_max_abs_error_deg": 0.5, "pitch_mean_deg": 0.3,
              "course_change_deg": 3.0, "altitude_change_m": 0.1}
"""How far a profile's metrics may differ from the paper profile's on the same flight (and its loop-closure gap
must stay below LOOP_CLOSURE_LIMIT_M)."""
LOOP_CLOSURE_LIMIT_M = 1e-4
ANGLES_MOD_360 = ("course_change_deg",)
"""Metrics that are angles in degrees known modulo a turn: their differences are taken in [−180°, 180°)."""
STUDY_FLIGHTS = {
    "free_flight": "",
    "roll_stand": "roll_gimbal.yaml",
    "gust": "disturbances: {gust: {amplitude: 0.25, direction: [0.0, 1.0, 0.0], start: 2.0, duration: 0.3}}",
}
"""The flights the profiles are validated on: the default free flight (the banking turn, the cycle MPC), the
roll stand (the collocation controller at 200 Hz, run without its wall-time budget so that its flight is
the same on any machine) and the free flight through a lateral 1-cosine gust of 0.25 m/s during the bank
(the largest that all of lateral_gust.yaml's start times survive)."""
SWEEP = ([{"aero": {"update_period": period}} for period in (2e-4, 5e-4, 1e-3, 2e-3, 5e-3)]
         + [{"plant": {"time_step": step}, "aero": {"update_period": 1e-3}} for step in (1.25e-4, 2e-4, 2.5e-4)])
"""The settings of the error-versus-speed curve, each over the paper's: Σ_Aero's update period at the
paper's plant step, then the plant's step with Σ_Aero every 1 ms."""


def study_scenario(flight: str, duration: float, layer: str = ""):
    """The Scenario of STUDY_FLIGHTS[`flight`] flown for `duration` s, with the YAML `layer` over it."""
    from aerobat_drake.scenario import SCENARIO_DIRECTORY, load_scenario

    spec = STUDY_FLIGHTS[flight]
    filename = SCENARIO_DIRECTORY / spec if spec.endswith(".yaml") else None
    scenario = load_scenario(filename, data=None if filename is not None else (spec or None))
    if filename is not None and hasattr(scenario.controller, "sqp_time_budget"):
        scenario.controller.sqp_time_budget = 0.0
    scenario.duration = duration
    return load_scenario(data=layer, defaults=scenario) if layer else scenario


def fly(scenario) -> tuple[float, dict]:
    """(wall s per simulated s, the study's metrics) of one flight."""
    from aerobat_drake.diagram import build_diagram, simulate
    from aerobat_drake.outputs.metrics import run_metrics

    handles = build_diagram(scenario)
    result = simulate(handles)
    metrics = run_metrics(handles, result)[1]
    study = {name: metrics[name] for name in TOLERANCES if name in metrics}
    study["altitude_change_m"] = metrics["displacement_m"][2]
    study["loop_closure_max_gap_m"] = metrics["loop_closure_max_gap_m"]
    return result.wall_time / scenario.duration, study


def differences(metrics: dict, reference: dict) -> dict:
    """metrics − reference for each of TOLERANCES (None where either is None), whether each is within its
    tolerance, the loop-closure gap and whether it is below LOOP_CLOSURE_LIMIT_M, and `all_within`."""
    result, within = {}, {}
    for name, tolerance in TOLERANCES.items():
        a, b = metrics.get(name), reference.get(name)
        result[name] = None if a is None or b is None else a - b
        if name in ANGLES_MOD_360 and result[name] is not None:  # a course of ±180° on a stand is one course
            result[name] = (result[name] + 180.0) % 360.0 - 180.0
        within[name] = result[name] is None or abs(result[name]) <= tolerance
    result["loop_closure_max_gap_m"] = metrics["loop_closure_max_gap_m"]
    within["loop_closure_max_gap_m"] = metrics["loop_closure_max_gap_m"] < LOOP_CLOSURE_LIMIT_M
    return {**result, "within_tolerance": within, "all_within": all(within.values())}


def compare_profiles(repeats: int = 2, duration: float = 5.0, flights=tuple(STUDY_FLIGHTS), progress=None) -> dict:
    """The profile comparison (module docstring); each wall time the median of `repeats` flights."""
    note = progress or (lambda message: None)
    per_flight = {}
    for flight in flights:
        walls = {name: [] for name in FIDELITY_PROFILES}
        metrics = {}
        for _ in range(repeats):
            for name in FIDELITY_PROFILES:
                note(f"profile '{name}', flight '{flight}' ({duration} s)")
                wall, metrics[name] = fly(study_scenario(flight, duration, f"fidelity: {name}"))
                walls[name].append(wall)
        per_flight[flight] = {name: {"wall_per_sim_s": statistics.median(walls[name]), "metrics": metrics[name]}
                              for name in FIDELITY_PROFILES}
        paper = per_flight[flight]["paper"]
        for name in FIDELITY_PROFILES:
            if name != "paper":
                entry = per_flight[flight][name]
                entry["speedup_vs_paper"] = paper["wall_per_sim_s"] / entry["wall_per_sim_s"]
                entry["metric_differences"] = differences(entry["metrics"], paper["metrics"])
    main = per_flight[flights[0]]
    report = {name: {key: value for key, value in main[name].items() if key != "metrics"} for name in FIDELITY_PROFILES}
    report["flights"] = per_flight
    report["settings"] = {"repeats": repeats, "duration_s": duration, "profiles": FIDELITY_PROFILES,
                          "tolerances": TOLERANCES}
    return report


def fidelity_sweep(duration: float = 5.0, sweep=SWEEP, progress=None) -> dict:
    """The error-versus-speed curve's points (module docstring): per point its settings, speed-up over the
    paper's flight (timed just before and just after it) and metric differences."""
    import yaml

    note = progress or (lambda message: None)
    note(f"the paper's free flight ({duration} s)")
    wall_paper, paper = fly(study_scenario("free_flight", duration))
    points = []
    for settings in sweep:
        note(f"free flight with {settings} ({duration} s)")
        wall, metrics = fly(study_scenario("free_flight", duration, yaml.safe_dump(settings)))
        wall_after, _ = fly(study_scenario("free_flight", duration))
        points.append({"settings": settings, "wall_per_sim_s": wall,
                       "paper_wall_per_sim_s": 0.5 * (wall_paper + wall_after),
                       "speedup_vs_paper": 0.5 * (wall_paper + wall_after) / wall,
                       "metric_differences": differences(metrics, paper)})
        wall_paper = wall_after
    return {"paper_metrics": paper, "points": points}
