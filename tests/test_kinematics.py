"""The loop-closure solver against the reference's check values and its own consistency."""

import math

import numpy as np
import pytest

from aerobat_drake.robot.kinematics import (
    _NEWTON_TOL,
    NOMINAL_REGULATOR_LENGTHS,
    REGULATOR_STROKES,
    armwing_rates,
    loop_jacobians,
    loop_residual,
    solve_armwing,
    sweep_crank_cycle,
)


def smallest_singular_value(pose) -> float:
    """σ_min of the loop equations' Jacobian in the unknowns at a pose: a residual r moves the solution by
    at most |r|/σ_min (first order)."""
    return float(np.linalg.svd(loop_jacobians(pose.unknowns, pose.crank, pose.regulator_lengths)[0])[1].min())


def test_reference_branch_at_minus_90_degrees():
    pose = solve_armwing(math.radians(-90), *NOMINAL_REGULATOR_LENGTHS)
    # AEROBAT.md check values (two decimals).
    np.testing.assert_allclose(np.degrees(pose.unknowns), [51.06, 83.04, 11.35, -16.08, 28.38, -47.41], atol=0.01)
    # Newton's stopping rule (it returns once |r| < _NEWTON_TOL, 1e-13 m; measured 4e-18).
    assert np.linalg.norm(loop_residual(pose.unknowns, pose.crank, pose.regulator_lengths)) < _NEWTON_TOL


def test_nominal_cycle_ranges_and_downstroke_fraction():
    poses = sweep_crank_cycle(samples=3600)
    shoulder = np.degrees([p.shoulder for p in poses])
    elbow = np.degrees([p.elbow for p in poses])
    assert shoulder.min() == pytest.approx(-83.52, abs=0.01)
    assert shoulder.max() == pytest.approx(29.40, abs=0.01)
    assert elbow.min() == pytest.approx(-108.9, abs=0.05)
    assert elbow.max() == pytest.approx(45.7, abs=0.05)
    # The crank turns +θ1 and θ5 decreases first; the downstroke (shoulder max → min) is 49.9 % of the cycle.
    assert shoulder[1] < shoulder[0]
    i_max, i_min = int(np.argmax(shoulder)), int(np.argmin(shoulder))
    assert ((i_min - i_max) % 3600) / 3600 == pytest.approx(0.499, abs=0.002)
    # Extended on the downstroke (the elbow's maximum falls in it), folded on the upstroke.
    assert (int(np.argmax(elbow)) - i_max) % 3600 < (i_min - i_max) % 3600


def test_rates_match_finite_differences():
    lengths = NOMINAL_REGULATOR_LENGTHS + [2e-3, 1e-3, 0.5e-3]
    pose = solve_armwing(0.7, *lengths)
    crank_rate, length_rates = 62.8, np.array([0.01, -0.02, 0.005])
    h = 1e-7
    ahead = solve_armwing(0.7 + h * crank_rate, *(lengths + h * length_rates), previous=pose)
    behind = solve_armwing(0.7 - h * crank_rate, *(lengths - h * length_rates), previous=pose)
    # The central difference's truncation is O(h²) (~1e-10 rad/s here, within rtol); each solve's error is
    # at most |r|/σ_min, over 2h. Newton's stopping rule alone (|r| < 1e-13 m) would allow 3e-4 rad/s; it
    # converges quadratically, far below it, so the solves' own residuals bound that part (measured 2e-17 m).
    residuals = [np.linalg.norm(loop_residual(p.unknowns, p.crank, p.regulator_lengths)) for p in (ahead, behind)]
    noise = sum(residuals) / (smallest_singular_value(pose) * 2 * h)
    assert noise < 1e-6  # rad/s: the comparison still resolves the rates (13–73 rad/s)
    np.testing.assert_allclose(armwing_rates(pose, crank_rate, length_rates),
                               (ahead.unknowns - behind.unknowns) / (2 * h), rtol=1e-5, atol=1e-6 + noise)


def test_solution_is_periodic_in_the_crank_and_independent_of_the_path():
    lengths = NOMINAL_REGULATOR_LENGTHS
    direct = solve_armwing(2.0, *lengths)
    wrapped = solve_armwing(2.0 - 2 * math.pi, *lengths)
    continued = sweep_crank_cycle(samples=360)
    near = min(continued, key=lambda p: abs(((p.crank - 2.0 + math.pi) % (2 * math.pi)) - math.pi))
    # Solutions of the same equations, each within Newton's stopping rule (|r| < 1e-13 m): they differ by
    # at most 2·_NEWTON_TOL/σ_min (2e-10 rad here; measured 9e-16).
    np.testing.assert_allclose(direct.unknowns, wrapped.unknowns, atol=2 * _NEWTON_TOL / smallest_singular_value(direct))
    again = solve_armwing(near.crank, *lengths)
    np.testing.assert_allclose(again.unknowns, near.unknowns, atol=2 * _NEWTON_TOL / smallest_singular_value(again))


@pytest.mark.parametrize("corner", range(8))
def test_every_stroke_corner_assembles_over_a_full_turn(corner):
    lengths = [s.maximum if corner >> k & 1 else s.minimum for k, s in enumerate(REGULATOR_STROKES)]
    poses = sweep_crank_cycle(lengths, samples=180)
    residuals = [np.linalg.norm(loop_residual(p.unknowns, p.crank, p.regulator_lengths)) for p in poses]
    # What solve_armwing accepts: Newton stops below 1e-13 m (measured up to 9e-14 m) and takes at most
    # 1e-10 m after its iteration limit (near a toggle).
    assert max(residuals) < 1e-10


def test_l3b_changes_the_shoulder_and_l5_changes_only_the_elbow():
    def ranges(lengths):
        poses = sweep_crank_cycle(lengths, samples=360)
        return np.ptp([p.shoulder for p in poses]), np.ptp([p.elbow for p in poses])

    nominal = ranges(NOMINAL_REGULATOR_LENGTHS)
    longer_l3b = ranges(NOMINAL_REGULATOR_LENGTHS + [4e-3, 0, 0])
    longer_l5a = ranges(NOMINAL_REGULATOR_LENGTHS + [0, 4e-3, 0])
    assert longer_l3b[0] < nominal[0] - math.radians(10)
    assert longer_l5a[0] == pytest.approx(nominal[0], abs=1e-12)
    assert abs(longer_l5a[1] - nominal[1]) > math.radians(5)


def test_lengths_outside_the_stroke_are_named():
    with pytest.raises(ValueError, match="l5a"):
        solve_armwing(0.0, 6.71e-3, 30e-3, 10e-3)
    with pytest.raises(ValueError, match="l3b"):
        solve_armwing(0.0, 1e-3, 11.18e-3, 10e-3)


def test_a_linkage_that_cannot_assemble_is_reported():
    import dataclasses

    from aerobat_drake.robot.kinematics import ArmwingGeometry

    short_coupler = dataclasses.replace(ArmwingGeometry(), l2a=10e-3)
    with pytest.raises(ValueError, match="cannot assemble"):
        solve_armwing(0.0, *NOMINAL_REGULATOR_LENGTHS, geometry=short_coupler)
