"""The trim routine: the periodic lag response against a closed form, the cycle averages' symmetry."""

import math

import numpy as np
import pytest

from aerobat_drake.aero.indicial_aero import AeroConfig, periodic_lag_response
from aerobat_drake.aero.prescribed_motion import PrescribedFlapping
from aerobat_drake.flight.trim import cycle_average


def test_periodic_lag_response_of_a_forced_first_order_lag():
    """ξ̇ = −a ξ + b cos ωt has the periodic solution b (a cos ωt + ω sin ωt) / (a² + ω²)."""
    a, b, omega, n = 30.0, 2.0, 2 * math.pi * 10, 400
    dt = 2 * math.pi / omega / n
    t = dt * np.arange(n)
    A = np.tile([[[-a, 0.0], [0.0, -2 * a]]], (n, 1, 1))
    forcing = np.stack([b * np.cos(omega * t), np.full(n, 3.0)], axis=1)
    xi = periodic_lag_response(A, forcing, dt)
    exact = b * (a * np.cos(omega * t) + omega * np.sin(omega * t)) / (a**2 + omega**2)
    np.testing.assert_allclose(xi[:, 0], exact, atol=1e-4 * b / omega)  # trapezoid: O((ω dt)²)
    np.testing.assert_allclose(xi[:, 1], 3.0 / (2 * a), rtol=1e-12)     # constant forcing: the steady state


@pytest.fixture(scope="module")
def nominal_average():
    return cycle_average(AeroConfig(), PrescribedFlapping(samples=120), 2.0, math.radians(-10.0))


def test_mirror_symmetric_gait_has_no_mean_side_force(nominal_average):
    assert abs(nominal_average.side_force) < 1e-9 * abs(nominal_average.lift)


def test_cycle_average_does_not_depend_on_the_sampling_once_resolved(nominal_average):
    fine = cycle_average(AeroConfig(), PrescribedFlapping(samples=360), 2.0, math.radians(-10.0))
    for name in ("thrust", "lift", "pitch_moment"):
        assert getattr(fine, name) == pytest.approx(getattr(nominal_average, name), rel=0.03, abs=1e-3)


def test_committed_cycle_averaged_trim_is_level_flight_at_the_papers_pitch():
    """aerobat_drake/models/trim.json: re-evaluated at its point, the steady-body cycle average is level,
    unaccelerated flight within the tolerance at the paper's −10° pitch, every regulator inside its stroke."""
    import json

    from aerobat_drake.flight.trim import GRAVITY, TrimConfig, trim_residuals
    from aerobat_drake.flight.trim_file import TRIM_FILE
    from aerobat_drake.robot.kinematics import REGULATOR_STROKES
    from aerobat_drake.robot.model_file import ModelConfig

    data = json.loads(TRIM_FILE.read_text())
    config = TrimConfig()
    assert data["pitch"] == pytest.approx(math.radians(-10.0)) and data["trimmed"]
    lengths = data["regulator_lengths"]
    for length, stroke in zip(lengths, REGULATOR_STROKES):
        assert stroke.minimum < length < stroke.maximum
    motion = PrescribedFlapping(left_lengths=lengths, right_lengths=lengths, samples=config.final_samples)
    residuals = trim_residuals(cycle_average(AeroConfig(), motion, data["speed"], data["pitch"]),
                               ModelConfig().total_mass * GRAVITY, config.reference_chord)
    assert np.all(np.abs(residuals) <= config.tolerance)
    # The file records these residuals: the same computation (no iteration), so only round-off differs
    # (measured 2e-15 across BLAS kernels); 1e-9 would catch a file left stale by a change of the model.
    np.testing.assert_allclose(residuals, data["residuals"], atol=1e-9)
