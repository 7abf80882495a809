"""The paper's collocation controller (Section IV) as a Drake LeafSystem with a 200 Hz discrete update.

The program (built once, re-solved every tick) over n knots t_k = k·h, h = t_f/(n − 1), k = 0..n−1:

    decision vector  𝒴 = [Y_1 … Y_n, Ω_1 … Ω_n, t_f]      (17 n + 6 n + 1 = 116 for n = 5)
    minimise         J = Σ_i (z_i − z_ref)ᵀ C (z_i − z_ref) + r Σ_i |Ω_i − L_nom|²,  z = [roll, pitch, ω_B]
    subject to       Y_1 = measured state                                 (boundary condition)
                     Hermite–Simpson collocation at the n − 1 interval midpoints
                     L_min ≤ Ω_i ≤ L_max, L_min ≤ L_i ≤ L_max for i ≥ 2      (regulator strokes)
                     t_f,min ≤ t_f ≤ t_f,max

Y, Ω and F are those of :mod:`aerobat_drake.prediction`. States between knots are the paper's cubic
Hermite polynomials (eq. cubic-lobatto) with F at the knots, Ω is linear between knots; the cubic's
derivative at each interval's midpoint must equal F there, which is the compressed Hermite–Simpson defect

    d_k = Y_{k+1} − Y_k − (h/6)(F_k + 4 F_c + F_{k+1}),
    F_c = F(Y_c, (Ω_k + Ω_{k+1})/2, φ(t_k + h/2)),  Y_c = (Y_k + Y_{k+1})/2 + (h/8)(F_k − F_{k+1}),

with the crank angle φ(t) = φ0 + 2πf t. The defects are one vectorised NumPy constraint with analytic
gradients (no AutoDiff of Python code). The term r|Ω − L_nom|² (`command_weight`, not in the paper) makes
the optimum unique where the cost does not depend on a regulator; set it to 0 for the paper's cost.

Each tick the controller sets the initial-state bounds, φ0, the air velocity and the references in the
program it built once, warm-starts from its previous solution shifted by one period, and solves with
SNOPT (default) or IPOPT. The output is Ω_1, the optimal command at the current knot, held until the
next tick (L_nom before the first). **Failure policy:** if the solver does not report success (infeasible, iteration
or time limit, numerical trouble) or returns a non-finite command, the controller holds the last good
command, counts the failure and logs it; the simulation never stops because of the controller.

:func:`solve_direct_collocation` is the same problem written with Drake's ``DirectCollocation`` on
:func:`aerobat_drake.prediction.PredictionSystem_` (the reference for tests and the benchmark baseline).

Cost of a solve (aerobat_drake.benchmark.controller_solve_times): a warm SNOPT solve takes 15–30 defect
evaluations (SNOPT rebuilds its quasi-Newton Hessian from scratch on every call: Drake passes it no
Hessian or multipliers), each about 0.5 ms of NumPy and 0.7–0.9 ms inside SNOPT and Drake, so a solve is
tens of milliseconds, not the 5 ms of a real 200 Hz budget. Large BLAS products are kept out of the
evaluation: multi-threaded OpenBLAS on a busy 2-core machine made them 10–50× slower.
"""


import dataclasses
import logging
import math
import time
from pathlib import Path

import numpy as np
from pydrake.planning import DirectCollocation
from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.solvers import (
    IpoptSolver,
    MathematicalProgram,
    MathematicalProgramResult,
    SnoptSolver,
    SolverOptions,
)
from pydrake.systems.framework import LeafSystem

from aerobat_drake.config import (
    ConfigError,
    check_choice,
    check_interval,
    check_length,
    check_nonnegative,
    check_positive,
)
from aerobat_drake.prediction import (
    LENGTHS,
    NUM_REGULATORS,
    NUM_STATES,
    OMEGA,
    PITCH,
    RATES,
    ROLL,
    PredictionModel,
    PredictionSystem_,
)

_log = logging.getLogger(__name__)

NUM_TRACKED = 5
"""z = [roll, pitch, ωx, ωy, ωz]."""
TRACKED = np.array([ROLL, PITCH, 14, 15, 16])
"""Indices of z in Y."""

STATISTICS = ("wall_time", "evaluations", "status", "cost", "solves", "failures", "horizon", "success")
"""Entries of the `solve_statistics` output: solve wall time (s); gradient evaluations of the defect
constraint during the solve (the iteration count; Drake's solver details do not report iterations); the
solver's status code (SNOPT `info`, IPOPT `status`); the cost J; cumulative solves; cumulative failures;
the optimal t_f (s); 1 if the last solve succeeded, else 0."""

_STATE_SCALE = np.array([1e-3] * 6 + [0.1] * 6 + [0.1, 0.1] + [1.0] * 3)
"""Typical magnitudes of Y (m, m/s, rad, rad/s): variable scaling and defect-row scaling."""
_COMMAND_SCALE = 1e-3
_HORIZON_SCALE = 1e-4


@dataclasses.dataclass
class ControllerConfig:
    """Settings of :class:`CollocationController` (SI units, radians)."""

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
    solver: str = "snopt"
    """"snopt" or "ipopt"."""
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
        check_interval(f"{path}.horizon_bounds", *self.horizon_bounds, within=(1e-4, 10.0))
        check_length(f"{path}.weights", self.weights, NUM_TRACKED)
        for i, w in enumerate(self.weights):
            check_nonnegative(f"{path}.weights[{i}]", w)
        if not any(w > 0 for w in self.weights):
            raise ConfigError(f"{path}.weights = {self.weights!r} is invalid: at least one weight must be > 0")
        check_nonnegative(f"{path}.command_weight", self.command_weight)
        check_choice(f"{path}.solver", self.solver, ("snopt", "ipopt"))
        for name in ("snopt_options", "ipopt_options"):
            for key, value in getattr(self, name).items():
                if not math.isfinite(value):
                    raise ConfigError(f"{path}.{name}[{key!r}] = {value!r} is invalid: must be finite")


def knot_times(horizon: float, knots: int) -> np.ndarray:
    """t_k = k·t_f/(n − 1), s."""
    return np.linspace(0.0, horizon, knots)


def hermite_simpson_defects(model: PredictionModel, states, commands, horizon: float, phase0: float,
                            air_velocity_B=None, jacobian: bool = False):
    """Compressed Hermite–Simpson defects of a knot sequence, and optionally their analytic Jacobian.

    Args:
        states: (n, 17) Y at the knots; commands: (n, 6) Ω at the knots, m; horizon: t_f, s;
        phase0: crank angle at the first knot, rad; air_velocity_B: v_B (3), m/s.

    Returns:
        defects (n − 1, 17) in the units of Y, and if `jacobian`, their derivative (17(n − 1), 23n + 1)
        with respect to 𝒴 = [Y_1 … Y_n, Ω_1 … Ω_n, t_f].
    """
    y = np.asarray(states, dtype=float)
    u = np.asarray(commands, dtype=float)
    n = y.shape[0]
    m = n - 1
    h = horizon / m
    rate = model.phase_rate
    k = np.arange(n)
    f, fy, fu, fphi = model.derivatives_and_jacobians(y, u, phase0 + rate * h * k, air_velocity_B, jacobian)
    yc = 0.5 * (y[:-1] + y[1:]) + (h / 8) * (f[:-1] - f[1:])
    uc = 0.5 * (u[:-1] + u[1:])
    kc = k[:-1] + 0.5
    fc, fcy, _, fcphi = model.derivatives_and_jacobians(yc, uc, phase0 + rate * h * kc, air_velocity_B, jacobian)
    defects = y[1:] - y[:-1] - (h / 6) * (f[:-1] + 4 * fc + f[1:])
    if not jacobian:
        return defects

    ns, nu = NUM_STATES, NUM_REGULATORS
    eye = np.eye(ns)
    # d/dt_f of F at the knots and of Y_c (through h and through the phases).
    df_dtf = fphi * (rate * k / m)[:, None]
    dyc_dtf = (f[:-1] - f[1:]) / (8 * m) + (h / 8) * (df_dtf[:-1] - df_dtf[1:])
    a0, a1 = fy[:-1], fy[1:]
    # Y_c = (Y_k + Y_{k+1})/2 + (h/8)(F_k − F_{k+1}), so ∂F_c/∂Y_k = F_c,Y (I/2 + (h/8) A_k), etc.
    fcy_a0, fcy_a1 = fcy @ a0, fcy @ a1
    fcy_fu = (h / 8) * (fcy @ fu)
    dfc_dtf = np.einsum("nij,nj->ni", fcy, dyc_dtf) + fcphi * (rate * kc / m)[:, None]

    jac = np.zeros((m, ns, (ns + nu) * n + 1))
    rows = np.arange(m)
    jac_y = jac[:, :, :ns * n].reshape(m, ns, n, ns)
    jac_u = jac[:, :, ns * n:(ns + nu) * n].reshape(m, ns, n, nu)
    jac_y[rows, :, rows, :] = -eye - (h / 6) * (a0 + 2 * fcy + (h / 2) * fcy_a0)
    jac_y[rows, :, rows + 1, :] = eye - (h / 6) * (a1 + 2 * fcy - (h / 2) * fcy_a1)
    jac_u[rows, :, rows, :] = -(h / 6) * (3 * fu + 4 * fcy_fu)
    jac_u[rows, :, rows + 1, :] = -(h / 6) * (3 * fu - 4 * fcy_fu)
    jac[:, :, -1] = (-(f[:-1] + 4 * fc + f[1:]) / (6 * m)
                     - (h / 6) * (df_dtf[:-1] + 4 * dfc_dtf + df_dtf[1:]))
    return defects, jac.reshape(m * ns, -1)


def hermite_interpolate(model: PredictionModel, states, commands, horizon: float, phase0: float, times,
                        air_velocity_B=None):
    """The paper's cubic Hermite interpolant Ỹ(t) and the linear Ω̃(t) at `times` (s, clamped to [0, t_f])."""
    y = np.asarray(states, dtype=float)
    u = np.asarray(commands, dtype=float)
    n = y.shape[0]
    h = horizon / (n - 1)
    f = model.derivatives(y, u, phase0 + model.phase_rate * knot_times(horizon, n), air_velocity_B)
    t = np.clip(np.atleast_1d(np.asarray(times, dtype=float)), 0.0, horizon)
    j = np.minimum((t / h).astype(int), n - 2)
    s = (t - j * h)[:, None] / h
    c0, c1 = y[j], h * f[j]
    c2 = -3 * y[j] - 2 * h * f[j] + 3 * y[j + 1] - h * f[j + 1]
    c3 = 2 * y[j] + h * f[j] - 2 * y[j + 1] + h * f[j + 1]
    y_t = c0 + c1 * s + c2 * s**2 + c3 * s**3
    u_t = u[j] + s * (u[j + 1] - u[j])
    return y_t, u_t


@dataclasses.dataclass
class CollocationSolution:
    """One solve: knot states (n, 17), commands (n, 6), t_f (s), and the solver's report."""

    states: np.ndarray
    commands: np.ndarray
    horizon: float
    success: bool
    status: int
    cost: float
    wall_time: float
    evaluations: int
    solver: str
    result: MathematicalProgramResult | None = None

    @property
    def decision_vector(self) -> np.ndarray:
        """𝒴 = [Y_1 … Y_n, Ω_1 … Ω_n, t_f]."""
        return np.concatenate([self.states.ravel(), self.commands.ravel(), [self.horizon]])


def _solver_options(config: ControllerConfig) -> SolverOptions:
    options = SolverOptions()
    snopt, ipopt = SnoptSolver.id(), IpoptSolver.id()
    for key, value in config.snopt_options.items():
        options.SetOption(snopt, key, float(value))
    for key, value in config.snopt_int_options.items():
        options.SetOption(snopt, key, int(value))
    for key, value in config.ipopt_options.items():
        options.SetOption(ipopt, key, float(value))
    for key, value in config.ipopt_int_options.items():
        options.SetOption(ipopt, key, int(value))
    return options


def _solver_status(result: MathematicalProgramResult) -> int:
    details = result.get_solver_details()
    return int(details.info) if hasattr(details, "info") else int(details.status)


class CollocationProgram:
    """The Hermite–Simpson MathematicalProgram, built once; :meth:`solve` updates it and solves.

    Attributes kept for inspection: `prog`, `states` (n, 17) and `commands` (n, 6) decision-variable
    arrays, `horizon` (t_f), and the bindings `initial_state`, `defects`, `state_strokes`,
    `command_strokes`, `horizon_bounds`, `tracking_cost`, `command_cost`.
    """

    def __init__(self, model: PredictionModel, config: ControllerConfig = ControllerConfig(), solver: str | None = None):
        config.validate("controller")
        self.model = model
        self.config = config
        self.solver_name = solver or config.solver
        check_choice("solver", self.solver_name, ("snopt", "ipopt"))
        self.solver = SnoptSolver() if self.solver_name == "snopt" else IpoptSolver()
        if not self.solver.available():
            raise RuntimeError(f"the {self.solver_name} solver is not available in this Drake build")
        self.options = _solver_options(config)
        n = config.knots
        self.knots = n
        prog = self.prog = MathematicalProgram()
        # Created knot by knot so that the program's variable order is 𝒴's order.
        self.states = np.array([prog.NewContinuousVariables(NUM_STATES, f"Y{i + 1}") for i in range(n)])
        self.commands = np.array([prog.NewContinuousVariables(NUM_REGULATORS, f"Omega{i + 1}") for i in range(n)])
        self.horizon = prog.NewContinuousVariables(1, "t_f")[0]
        self.variables = np.concatenate([self.states.ravel(), self.commands.ravel(), [self.horizon]])
        for i in range(n):
            for j in range(NUM_STATES):
                prog.SetVariableScaling(self.states[i, j], _STATE_SCALE[j])
            for j in range(NUM_REGULATORS):
                prog.SetVariableScaling(self.commands[i, j], _COMMAND_SCALE)
        prog.SetVariableScaling(self.horizon, _HORIZON_SCALE)

        # Parameters the defect constraint reads, set by solve() (the program is scratch, not state).
        self._phase0 = 0.0
        self._air_velocity = model.air_velocity_nominal.copy()
        self.evaluations = 0
        row_scale = np.tile(1.0 / _STATE_SCALE, n - 1)
        self._row_scale = row_scale
        self._identity = np.eye(self.variables.size)
        num_defects = NUM_STATES * (n - 1)
        self.defects = prog.AddConstraint(self._defect_function, np.zeros(num_defects), np.zeros(num_defects),
                                          self.variables, "hermite_simpson_defects")
        self.defects.evaluator().SetGradientSparsityPattern(self._defect_sparsity())

        self.initial_state = prog.AddBoundingBoxConstraint(np.zeros(NUM_STATES), np.zeros(NUM_STATES), self.states[0])
        self.initial_state.evaluator().set_description("initial_state")
        self.state_strokes = prog.AddBoundingBoxConstraint(
            np.tile(model.lengths_min, n - 1), np.tile(model.lengths_max, n - 1), self.states[1:, LENGTHS].ravel())
        self.state_strokes.evaluator().set_description("regulator_length_strokes")
        self.command_strokes = prog.AddBoundingBoxConstraint(
            np.tile(model.lengths_min, n), np.tile(model.lengths_max, n), self.commands.ravel())
        self.command_strokes.evaluator().set_description("regulator_command_strokes")
        self.horizon_bounds = prog.AddBoundingBoxConstraint(*config.horizon_bounds, self.horizon)
        self.horizon_bounds.evaluator().set_description("horizon_bounds")

        self._z = self.states[:, TRACKED].ravel()
        self._weights = np.tile(np.asarray(config.weights, dtype=float), n)
        self.tracking_cost = prog.AddQuadraticCost(2 * np.diag(self._weights), np.zeros(self._z.size), 0.0, self._z,
                                                   is_convex=True)
        self.tracking_cost.evaluator().set_description("tracking_cost")
        r = config.command_weight
        self.command_cost = prog.AddQuadraticCost(2 * r * np.eye(NUM_REGULATORS * n),
                                                  -2 * r * np.tile(model.lengths_nominal, n),
                                                  r * n * float(model.lengths_nominal @ model.lengths_nominal),
                                                  self.commands.ravel(), is_convex=True)
        self.command_cost.evaluator().set_description("command_cost")

    def _defect_sparsity(self):
        n, ns, nu = self.knots, NUM_STATES, NUM_REGULATORS
        pattern = []
        for i in range(n - 1):
            cols = (list(range(ns * i, ns * (i + 2))) + list(range(ns * n + nu * i, ns * n + nu * (i + 2)))
                    + [(ns + nu) * n])
            pattern += [(ns * i + r, c) for r in range(ns) for c in cols]
        return pattern

    def _unpack(self, x):
        n, ns, nu = self.knots, NUM_STATES, NUM_REGULATORS
        return x[:ns * n].reshape(n, ns), x[ns * n:(ns + nu) * n].reshape(n, nu), x[-1]

    def _defect_function(self, x):
        if x.dtype == object:
            self.evaluations += 1
            value = ExtractValue(x).ravel()
            y, u, tf = self._unpack(value)
            d, jac = hermite_simpson_defects(self.model, y, u, tf, self._phase0, self._air_velocity, jacobian=True)
            jac *= self._row_scale[:, None]
            gradient = ExtractGradient(x)
            # The solvers pass a diagonal dx/dz (the variable scaling): scale columns instead of a
            # (multi-threaded BLAS) matrix product.
            diagonal = np.diagonal(gradient)
            if gradient.shape == self._identity.shape and np.array_equal(gradient, diagonal * self._identity):
                jac *= diagonal
            else:
                jac = jac @ gradient
            return InitializeAutoDiff(d.ravel() * self._row_scale, jac)
        y, u, tf = self._unpack(np.asarray(x, dtype=float))
        return hermite_simpson_defects(self.model, y, u, tf, self._phase0, self._air_velocity).ravel() * self._row_scale

    def set_problem(self, initial_state, phase0: float, reference, air_velocity_B=None) -> None:
        """Sets Y_1, φ0 (rad), z_ref = [roll_ref, pitch_ref, 0, 0, 0] and v_B (m/s) in the program."""
        y0 = np.asarray(initial_state, dtype=float)
        self.initial_state.evaluator().set_bounds(y0, y0)
        self._phase0 = float(phase0)
        self._air_velocity = (self.model.air_velocity_nominal if air_velocity_B is None
                              else np.asarray(air_velocity_B, dtype=float))
        z_ref = np.zeros(NUM_TRACKED)
        z_ref[:2] = reference
        z_ref = np.tile(z_ref, self.knots)
        self.tracking_cost.evaluator().UpdateCoefficients(
            2 * np.diag(self._weights), -2 * self._weights * z_ref, float(self._weights @ z_ref**2), is_convex=True)

    def solve(self, initial_state, phase0: float, reference, air_velocity_B=None, guess=None) -> CollocationSolution:
        """Solves from the measured Y_1 with the crank at φ0 (rad) toward [roll_ref, pitch_ref] (rad).

        `guess` is a decision vector 𝒴; by default every knot at the initial state, Ω = L_nom and t_f at
        the middle of its bounds.
        """
        self.set_problem(initial_state, phase0, reference, air_velocity_B)
        if guess is None:
            guess = self.constant_guess(initial_state)
        self.evaluations = 0
        start = time.perf_counter()
        result = self.solver.Solve(self.prog, np.asarray(guess, dtype=float), self.options)
        wall = time.perf_counter() - start
        y, u, tf = self._unpack(result.GetSolution(self.variables))
        return CollocationSolution(
            states=y.copy(), commands=u.copy(), horizon=float(tf), success=bool(result.is_success()),
            status=_solver_status(result), cost=float(result.get_optimal_cost()), wall_time=wall,
            evaluations=self.evaluations, solver=self.solver_name, result=result)

    def constant_guess(self, initial_state) -> np.ndarray:
        """𝒴 with every knot at `initial_state`, Ω = L_nom and t_f at the middle of its bounds."""
        n = self.knots
        y0 = np.asarray(initial_state, dtype=float)
        return np.concatenate([np.tile(y0, n), np.tile(self.model.lengths_nominal, n),
                               [0.5 * sum(self.config.horizon_bounds)]])

    def shifted_guess(self, previous, shift: float, initial_state, phase0_previous: float,
                      air_velocity_B=None) -> np.ndarray:
        """A warm start: the previous solution's Hermite interpolant resampled from t = `shift` (s) on.

        The new knots are at shift + k·h_prev (held at the previous t_f beyond it); Y_1 is replaced by the
        measured state and Ω is clamped to the strokes.
        """
        n, ns, nu = self.knots, NUM_STATES, NUM_REGULATORS
        y_prev = previous[:ns * n].reshape(n, ns)
        u_prev = previous[ns * n:(ns + nu) * n].reshape(n, nu)
        tf = float(previous[-1])
        times = shift + knot_times(tf, n)
        y, u = hermite_interpolate(self.model, y_prev, u_prev, tf, phase0_previous, times, air_velocity_B)
        y[0] = initial_state
        y[1:, LENGTHS] = np.clip(y[1:, LENGTHS], self.model.lengths_min, self.model.lengths_max)
        u = np.clip(u, self.model.lengths_min, self.model.lengths_max)
        tf = float(np.clip(tf, *self.config.horizon_bounds))
        return np.concatenate([y.ravel(), u.ravel(), [tf]])


def solve_direct_collocation(model: PredictionModel, config: ControllerConfig, initial_state, phase0: float,
                             reference, air_velocity_B=None, solver: str | None = None,
                             guess: CollocationSolution | None = None) -> CollocationSolution:
    """The same program with Drake's DirectCollocation on :func:`PredictionSystem_` (phase as a state).

    Equal time steps h = t_f/(n − 1) with t_f in `config.horizon_bounds`, the same cost, strokes and
    initial state; the crank angle's initial value is fixed to φ0. Built anew on every call (it is the
    reference and the benchmark baseline, not the controller).
    """
    n = config.knots
    lo, hi = config.horizon_bounds
    system = PredictionSystem_[None](model, air_velocity_B)
    context = system.CreateDefaultContext()
    dircol = DirectCollocation(system, context, num_time_samples=n, minimum_time_step=lo / (n - 1),
                     maximum_time_step=hi / (n - 1))
    prog = dircol.prog()
    dircol.AddEqualTimeIntervalsConstraints()
    x0 = np.concatenate([np.asarray(initial_state, dtype=float), [phase0]])
    prog.AddBoundingBoxConstraint(x0, x0, dircol.initial_state())
    for i in range(n):
        u = dircol.input(i)
        x = dircol.state(i)
        prog.AddBoundingBoxConstraint(model.lengths_min, model.lengths_max, u)
        if i > 0:
            prog.AddBoundingBoxConstraint(model.lengths_min, model.lengths_max, x[LENGTHS])
    weights = np.asarray(config.weights, dtype=float)
    z_ref = np.zeros(NUM_TRACKED)
    z_ref[:2] = reference
    r = config.command_weight
    for i in range(n):
        z = dircol.state(i)[TRACKED]
        prog.AddQuadraticCost(2 * np.diag(weights), -2 * weights * z_ref, float(weights @ z_ref**2), z, is_convex=True)
        prog.AddQuadraticCost(2 * r * np.eye(NUM_REGULATORS), -2 * r * model.lengths_nominal,
                              r * float(model.lengths_nominal @ model.lengths_nominal), dircol.input(i), is_convex=True)
    for i in range(n):
        for j in range(NUM_STATES):
            prog.SetVariableScaling(dircol.state(i)[j], _STATE_SCALE[j])
        for j in range(NUM_REGULATORS):
            prog.SetVariableScaling(dircol.input(i)[j], _COMMAND_SCALE)
    if guess is not None:
        phases = phase0 + model.phase_rate * knot_times(guess.horizon, n)
        for i in range(n):
            prog.SetInitialGuess(dircol.state(i), np.concatenate([guess.states[i], [phases[i]]]))
            prog.SetInitialGuess(dircol.input(i), guess.commands[i])
        prog.SetInitialGuess(dircol.time_step(0), [guess.horizon / (n - 1)])
        for i in range(1, n - 1):
            prog.SetInitialGuess(dircol.time_step(i), [guess.horizon / (n - 1)])
    else:
        for i in range(n):
            prog.SetInitialGuess(dircol.state(i), x0)
            prog.SetInitialGuess(dircol.input(i), model.lengths_nominal)
        for i in range(n - 1):
            prog.SetInitialGuess(dircol.time_step(i), [0.5 * (lo + hi) / (n - 1)])
    name = solver or config.solver
    solver_obj = SnoptSolver() if name == "snopt" else IpoptSolver()
    start = time.perf_counter()
    result = solver_obj.Solve(prog, None, _solver_options(config))
    wall = time.perf_counter() - start
    states = np.array([result.GetSolution(dircol.state(i))[:NUM_STATES] for i in range(n)])
    commands = np.array([result.GetSolution(dircol.input(i)) for i in range(n)])
    horizon = float(sum(result.GetSolution(dircol.time_step(i))[0] for i in range(n - 1)))
    return CollocationSolution(states, commands, horizon, bool(result.is_success()), _solver_status(result),
                               float(result.get_optimal_cost()), wall, 0, f"dircol-{name}", result)


class CollocationController(LeafSystem):
    """The collocation controller: a periodic discrete update that solves :class:`CollocationProgram`.

    Input ports:
        body_state (6): [roll, pitch, yaw] of R_WB (rad, Drake RollPitchYaw) and ω_B, the body's angular
            velocity expressed in B (rad/s).
        regulator_state (12): [L (6) m, L̇ (6) m/s] in the order [left L3b, L5a, L5b, right L3b, L5a, L5b].
        reference (2): [roll_ref, pitch_ref], rad.
        crank_angle (1), optional: θ1, rad; if unconnected, φ0 + 2πf t from the config and the model.
        air_velocity_B (3), optional: the body's velocity relative to the air in B, m/s; if unconnected,
            the model's identification value v_B0.

    Output ports (both from discrete state, so neither is direct-feedthrough):
        regulator_command (6): Ω, m.
        solve_statistics (8): see :data:`STATISTICS`.

    Discrete state groups: the command (6), the warm start 𝒴 of the last successful solve with its crank
    angle [𝒴, φ0, valid] and the statistics. A Simulator can therefore be reset and a Context cloned.
    """

    def __init__(self, model: PredictionModel, config: ControllerConfig = ControllerConfig()):
        LeafSystem.__init__(self)
        config.validate("controller")
        self.model = model
        self.config = config
        self.program = CollocationProgram(model, config)
        n = config.knots
        self._num_decisions = (NUM_STATES + NUM_REGULATORS) * n + 1

        self.body_state_input = self.DeclareVectorInputPort("body_state", 6)
        self.regulator_state_input = self.DeclareVectorInputPort("regulator_state", 12)
        self.reference_input = self.DeclareVectorInputPort("reference", 2)
        self.crank_angle_input = self.DeclareVectorInputPort("crank_angle", 1)
        self.air_velocity_input = self.DeclareVectorInputPort("air_velocity_B", 3)

        self._command_index = self.DeclareDiscreteState(model.lengths_nominal)
        self._warm_index = self.DeclareDiscreteState(np.zeros(self._num_decisions + 2))
        self._stats_index = self.DeclareDiscreteState(np.zeros(len(STATISTICS)))
        self.command_output = self.DeclareStateOutputPort("regulator_command", self._command_index)
        self.statistics_output = self.DeclareStateOutputPort("solve_statistics", self._stats_index)
        self.DeclarePeriodicDiscreteUpdateEvent(config.period, 0.0, self._update)

    def _crank_angle(self, context) -> float:
        if self.crank_angle_input.HasValue(context):
            return float(self.crank_angle_input.Eval(context)[0])
        return self.model.crank_angle_initial + self.model.phase_rate * context.get_time()

    def _update(self, context, discrete_state):
        body = self.body_state_input.Eval(context)
        regulators = self.regulator_state_input.Eval(context)
        reference = self.reference_input.Eval(context)
        air = self.air_velocity_input.Eval(context) if self.air_velocity_input.HasValue(context) else None
        phase0 = self._crank_angle(context)
        y0 = np.concatenate([regulators, body[:2], body[3:6]])

        warm = context.get_discrete_state(self._warm_index).get_value()
        stats = context.get_discrete_state(self._stats_index).get_value().copy()
        program = self.program
        guess = None
        if warm[-1] > 0.5:
            guess = program.shifted_guess(warm[:self._num_decisions], self.config.period, y0, warm[-2], air)
        if not np.all(np.isfinite(y0)):
            solution = None
        else:
            try:
                solution = program.solve(y0, phase0, reference, air, guess)
            except (RuntimeError, ValueError) as e:  # a solver that throws is a failure, not a crash
                _log.warning("collocation controller: solve raised at t = %.4f s: %s", context.get_time(), e)
                solution = None
        command = None if solution is None else solution.commands[0]
        ok = solution is not None and solution.success and np.all(np.isfinite(solution.decision_vector))
        stats[4] += 1
        if ok:
            discrete_state.get_mutable_vector(self._command_index).SetFromVector(command)
            discrete_state.get_mutable_vector(self._warm_index).SetFromVector(
                np.concatenate([solution.decision_vector, [phase0, 1.0]]))
        else:
            stats[5] += 1
            _log.warning("collocation controller: solve failed at t = %.4f s (status %s); holding the last command",
                         context.get_time(), None if solution is None else solution.status)
        if solution is not None:
            stats[0:4] = [solution.wall_time, solution.evaluations, solution.status, solution.cost]
            stats[6] = solution.horizon
        stats[7] = 1.0 if ok else 0.0
        discrete_state.get_mutable_vector(self._stats_index).SetFromVector(stats)
