"""The runner (aerobat-banking-turn) takes any scenario: without a controller it writes the metrics that do
not need one and null for those that do; without aerodynamics it leaves out the aerodynamic figures."""

import json
import math

import numpy as np
import pytest

from aerobat_drake_scripts.banking_turn import main

CONTROLLER_METRICS = ("roll_rms_error_deg", "roll_max_abs_error_deg")
MPC_METRICS = ("solves", "failures", "solve_ms_p50", "solve_ms_p99", "solve_ms_max")
PLAIN_METRICS = ("duration_s", "pitch_mean_deg", "pitch_osc_amplitude_deg", "yaw_change_deg", "course_change_deg",
                 "regulator_clamps", "loop_closure_max_gap_m", "wall_s", "realtime_factor")


def is_png(path) -> bool:
    return path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_run_without_controller_writes_null_controller_metrics_and_the_figures(tmp_path):
    scenario = tmp_path / "open_loop.yaml"
    scenario.write_text("control: false\n")
    out = tmp_path / "run"
    main(["--scenario", str(scenario), "--duration", "0.2", "--out", str(out)])

    metrics = json.loads((out / "metrics.json").read_text())
    for key in CONTROLLER_METRICS:
        assert metrics[key] is None, key
    assert metrics["mpc"] == dict.fromkeys(MPC_METRICS)  # every entry null
    for key in PLAIN_METRICS:
        assert isinstance(metrics[key], (int, float)) and math.isfinite(metrics[key]), key
    assert metrics["duration_s"] == 0.2
    assert len(metrics["displacement_m"]) == 3 and all(math.isfinite(v) for v in metrics["displacement_m"])
    assert metrics["displacement_m"][0] > 0.1  # it flew forward from the trim's speed (about 0.7 m/s)

    for name in ("top_view.png", "states.png", "wing_angles.png"):
        assert is_png(out / name), name
    logs = np.load(out / "logs.npz")
    assert "plant_state" in logs and "reference" not in logs
    assert (out / "replay.html").stat().st_size > 0


@pytest.mark.parametrize("aerodynamics", [True, False])
def test_the_aerodynamic_figures_are_drawn_only_with_aerodynamics(tmp_path, aerodynamics):
    # The bank starts at 0, so a 0.15 s run lasts through the "before the bank" cycle that is drawn.
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(f"aerodynamics: {str(aerodynamics).lower()}\ncontrol: false\n"
                        "reference: {roll_steps: [[0.0, 0.0]]}\n")
    out = tmp_path / "run"
    main(["--scenario", str(scenario), "--duration", "0.15", "--out", str(out), "--no-replay"])

    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["mpc"]["solves"] is None and isinstance(metrics["pitch_mean_deg"], float)
    for name in ("top_view.png", "states.png", "wing_angles.png"):
        assert is_png(out / name), name
    aero_figures = sorted(p.name for p in out.glob("*.png") if p.name.startswith(("frontal_", "vorticity_")))
    assert aero_figures == (["frontal_before_bank.png", "vorticity_before_bank.png"] if aerodynamics else [])
    assert not (out / "replay.html").exists()
