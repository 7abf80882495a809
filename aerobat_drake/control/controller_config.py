"""The collocation controller's settings (:class:`Collocation`, also its choice as a scenario's controller) and z = [roll, pitch, ω_B], the part of
the state Y that its cost tracks.
"""

import dataclasses
import math

import numpy as np

from aerobat_drake.config import (
    ConfigError,
    check_choice,
    check_interval,
    check_length,
    check_nonnegative,
    check_positive,
)
from aerobat_drake.control.state import PITCH, ROLL

NUM_TRACKED = 5
"""z = [roll, pitch, ωx, ωy, ωz]."""
TRACKED = np.array([ROLL, PITCH, 14, 15, 16])
"""Indices of z in Y."""


@dataclasses.dataclass
class Collocation:
    """The paper's collocation controller as a scenario's controller (``controller: !Collocation {...}``):
    its prediction model and the settings of :class:`CollocationController` (SI units, radians)."""

    model_file: str = ""
    """Its identified prediction model (JSON, scripts/identify_prediction_model.py); empty: the one shipped
    in aerobat_drake/models (prediction_model.json)."""

    period: float = 0.005
    """Update period, s (the paper: 200 Hz)."""
    knots: int = 5
    """n, the number of knots of the horizon (the paper's 5-step horizon)."""
    horizon_bounds: list[float] = dataclasses.field(default_factory=lambda: [0.02, 0.05])
    """[t_f,min, t_f,max], s: bounds of the horizon length t_f, a decision variable."""
    weights: list[float] = dataclasses.field(default_factory=lambda: [100.0, 100.0, 0.01, 0.01, 0.01])
    """Diagonal of C for z = [roll, pitch, ωx, ωy, ωz] (1/rad², s²/rad²). The paper gives no values; the
    small rate weights keep a short horizon from trading angle error for rate, and the overall scale sets
    how tightly SNOPT's relative optimality tolerance resolves the optimum."""
    command_weight: float = 1000.0
    """r, weight on |Ω_i − L_nom|² (1/m²): a regularisation (0 gives the paper's cost exactly)."""
    cycle_mean_measurement: bool = False
    """Feed the controller the flap-cycle mean of the measured attitude, rates and air velocity
    (sensors.CycleMeanFilter) instead of their instantaneous values: for a cycle-averaged prediction model
    (harmonics 0), which has no within-cycle swing to compare them with."""
    method: str = "sqp"
    """"sqp" (:class:`CollocationSQP`: quadratic programs on the linearised defects, within a 200 Hz
    budget) or "nlp" (:class:`CollocationProgram`: the solver iterates on the nonlinear program itself)."""
    solver: str = "snopt"
    """"snopt" or "ipopt": the solver of the program ("nlp") or of each quadratic program ("sqp")."""
    sqp_iterations: int = 3
    """At most this many SQP iterations per solve from a warm start."""
    sqp_exact_hessian_iterations: int = 1
    """In a warm-started solve, the first this many SQP iterations evaluate the Lagrangian's Hessian; the
    later ones keep the last (its constraint part: second derivatives of F cost as much as a QP). A cold
    start evaluates it in every iteration."""
    sqp_cold_start_iterations: int = 20
    """At most this many SQP iterations per solve from the constant guess (the first tick)."""
    sqp_defect_tolerance: float = 1e-6
    """The SQP has converged (stops early) when max_i |d_i|/s_i ≤ this (s: the typical magnitudes of Y:
    1 mm, 0.1 m/s, 0.1 rad, 1 rad/s) and its last step is within `sqp_step_tolerance`."""
    sqp_step_tolerance: float = 1e-4
    """... and max_i |δ𝒫_i|/s_i ≤ this (s: 1 mm for Ω, 10 ms for t_f)."""
    sqp_step_limits: list[float] = dataclasses.field(default_factory=lambda: [5e-3, 5e-3])
    """[ΔΩ (m), Δt_f (s)]: the largest change of each command and of t_f in one SQP iteration (a trust
    region: far from a solution, full steps on the linearisation wander; t_f enters F through the crank
    phases of all knots, with 12 harmonics)."""
    sqp_time_budget: float = 0.004
    """s; if > 0, no SQP iteration of a warm-started solve is started that would end after this wall time
    from the solve's start (estimated from the previous iteration): a real 200 Hz budget, which leaves the
    iteration count to the machine's speed and load. 0: the iteration limits alone (deterministic,
    reproducible runs). A cold start (the first tick) always runs to convergence or its iteration limit."""
    snopt_options: dict[str, float] = dataclasses.field(default_factory=lambda: {
        "Major feasibility tolerance": 1e-6,
        "Major optimality tolerance": 1e-4,
    })
    """Real-valued SNOPT options."""
    snopt_int_options: dict[str, int] = dataclasses.field(default_factory=lambda: {
        "Major iterations limit": 100,
        "Iterations limit": 2000,
        "Verify level": -1,
    })
    """Integer-valued SNOPT options. "Verify level" −1 skips SNOPT's finite-difference check of the
    gradients at every solve (tests/test_controller.py checks the analytic gradients instead)."""
    ipopt_options: dict[str, float] = dataclasses.field(default_factory=lambda: {"tol": 1e-8})
    """Real-valued IPOPT options."""
    ipopt_int_options: dict[str, int] = dataclasses.field(default_factory=lambda: {"max_iter": 200, "print_level": 0})
    """Integer-valued IPOPT options."""

    def validate(self, path: str) -> None:
        check_positive(f"{path}.period", self.period)
        if not (isinstance(self.knots, int) and 3 <= self.knots <= 50):
            raise ConfigError(f"{path}.knots = {self.knots!r} is invalid: must be an integer in [3, 50]")
        check_length(f"{path}.horizon_bounds", self.horizon_bounds, 2)
        check_interval(f"{path}.horizon_bounds", self.horizon_bounds, within=(1e-4, 10.0))
        check_length(f"{path}.weights", self.weights, NUM_TRACKED)
        for i, w in enumerate(self.weights):
            check_nonnegative(f"{path}.weights[{i}]", w)
        if not any(w > 0 for w in self.weights):
            raise ConfigError(f"{path}.weights = {self.weights!r} is invalid: at least one weight must be > 0")
        check_nonnegative(f"{path}.command_weight", self.command_weight)
        check_choice(f"{path}.method", self.method, ("sqp", "nlp"))
        check_choice(f"{path}.solver", self.solver, ("snopt", "ipopt"))
        for name in ("sqp_iterations", "sqp_exact_hessian_iterations", "sqp_cold_start_iterations"):
            value = getattr(self, name)
            if not (isinstance(value, int) and 1 <= value <= 1000):
                raise ConfigError(f"{path}.{name} = {value!r} is invalid: must be an integer in [1, 1000]")
        check_positive(f"{path}.sqp_defect_tolerance", self.sqp_defect_tolerance)
        check_positive(f"{path}.sqp_step_tolerance", self.sqp_step_tolerance)
        check_length(f"{path}.sqp_step_limits", self.sqp_step_limits, 2)
        for i, value in enumerate(self.sqp_step_limits):
            check_positive(f"{path}.sqp_step_limits[{i}]", value)
        check_nonnegative(f"{path}.sqp_time_budget", self.sqp_time_budget)
        for name in ("snopt_options", "ipopt_options"):
            for key, value in getattr(self, name).items():
                if not math.isfinite(value):
                    raise ConfigError(f"{path}.{name}[{key!r}] = {value!r} is invalid: must be finite")
