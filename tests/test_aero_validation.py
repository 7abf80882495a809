"""aerobat-validate-aero: its comparison metrics against closed forms, the one-line exit without the panel
method, a rerun from the cache without it, the cost section's numbers, and (when PteraSoftware is installed)
a coarse panel run."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from aerobat_drake.studies.aero_validation import (
    CASES,
    ValidationConfig,
    cycle_summary,
    lift_rms_difference,
    option_costs,
    panel_cache_path,
    panel_method_available,
    panel_parameters,
    run_panel_method,
)
from aerobat_drake_scripts.cli import BAD_INPUT_STATUS


def test_cycle_summary_and_rms_difference_of_sinusoids():
    """L = 0.1 + 0.6 cos(ωt − 135°) peaks at 135° of the cycle with amplitude 0.6; the RMS of the difference of
    two sinusoids A, B a phase δ apart is √((A² + B² − 2AB cos δ)/2), here on offset sample grids."""
    period = 0.1
    t = np.arange(60) * period / 60
    lift = 0.1 + 0.6 * np.cos(2 * math.pi * t / period - math.radians(135.0))
    summary = cycle_summary(t, lift, 0.02 + 0 * t, period)
    assert summary["mean_lift"] == pytest.approx(0.1) and summary["mean_thrust"] == pytest.approx(0.02)
    assert summary["lift_first_harmonic"] == pytest.approx(0.6)
    assert summary["lift_peak_phase_deg"] == pytest.approx(135.0)
    model_t = (np.arange(1000) + 0.5) * period / 1000 + 3 * period  # another cycle, half-step samples
    model = 0.1 + 0.3 * np.cos(2 * math.pi * model_t / period - math.radians(186.0))
    expected = math.sqrt((0.6**2 + 0.3**2 - 2 * 0.6 * 0.3 * math.cos(math.radians(51.0))) / 2)
    assert lift_rms_difference(model_t, model, t, lift, period) == pytest.approx(expected, rel=1e-4)


@pytest.mark.skipif(panel_method_available(), reason="PteraSoftware is installed")
def test_without_the_panel_method_the_command_says_so_in_one_line(tmp_path):
    run = subprocess.run([sys.executable, "-m", "aerobat_drake_scripts.validate_aero", "--out", str(tmp_path)],
                         capture_output=True, text=True)
    assert run.returncode == BAD_INPUT_STATUS
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "PteraSoftware 5.1.0" in lines[0] and "pip install -e '.[uvlm]'" in lines[0]


def test_a_rerun_from_the_cache_needs_no_panel_method(tmp_path):
    """A cached panel run (here a made-up steady one) is used as it is: only Σ_Aero flies, and the report and
    its table are written."""
    config, case = ValidationConfig(), CASES[0]
    parameters = panel_parameters(config, case, fine=False)
    path = panel_cache_path(tmp_path / "panel_method", parameters)
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps({"time": [0.0, 0.1], "lift": [0.05, 0.054], "thrust": [-0.001, -0.0015], "wall_s": 1.0,
                                "parameters": parameters}))
    run = subprocess.run([sys.executable, "-m", "aerobat_drake_scripts.validate_aero", "--out", str(tmp_path),
                          "--cases", case.name, "--variants", "paper", "all", "--no-convergence"],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    report = json.loads((tmp_path / "validation.json").read_text())
    entry = report["cases"][case.name]
    assert entry["panel_method"]["base"]["mean_lift"] == 0.054
    assert entry["variants"]["paper"]["comparison"]["mean_lift_ratio"] == pytest.approx(
        entry["variants"]["paper"]["mean_lift"] / 0.054)
    assert "| steady_5deg |" in (tmp_path / "validation.md").read_text()
    assert not (tmp_path / "lift_histories.png").exists()  # (no flapping case, no histories to draw)


def test_cost_section_measures_each_variant_against_the_paper_model():
    costs = option_costs(blocks=2, calls=20, variants=("paper", "all"))
    assert costs["cpu_ratio_to_paper"]["paper"] == 1.0 and costs["wall_ratio_to_paper"]["paper"] == 1.0
    assert all(v > 0 for v in costs["cpu_us_per_step"].values())


@pytest.mark.skipif(not panel_method_available(), reason="needs PteraSoftware (pip install -e '.[uvlm]')")
def test_coarse_panel_run_of_the_steady_wing():
    """The flat AR 3.6 rectangle at 5° on 3 × 6 panels a wing: its lift slope between the panel method's
    converged 3.39 /rad (6 × 12: docs/aero_validation.md) less 10 % and Helmbold's low-aspect-ratio formula
    2πAR/(2 + √(AR² + 4)) = 3.70 /rad, and no side force to speak of (the two wings mirror each other)."""
    config = ValidationConfig(chordwise_panels=3, spanwise_panels=6, steady_steps=60)
    run = run_panel_method(panel_parameters(config, CASES[0], fine=False))
    wing = config.wing
    q_s_alpha = 0.5 * 1.225 * config.speed**2 * wing.area * math.radians(config.incidence_deg)
    slope = run["lift"][-1] / q_s_alpha
    aspect_ratio = wing.span**2 / (wing.span * wing.chord)
    assert 0.9 * 3.39 < slope < 2 * math.pi * aspect_ratio / (2 + math.sqrt(aspect_ratio**2 + 4))
