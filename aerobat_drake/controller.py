"""The paper's collocation controller (Section IV) as a Drake LeafSystem with a 200 Hz discrete update.

The program over n knots t_k = k·h, h = t_f/(n − 1), k = 0..n−1:

    decision vector  𝒴 = [Y_1 … Y_n, Ω_1 … Ω_n, t_f]      (17 n + 6 n + 1 = 116 for n = 5)
    minimise         J = Σ_i (z_i − z_ref)ᵀ C (z_i − z_ref) + r Σ_i |Ω_i − L_nom|²,  z = [roll, pitch, ω_B]
    subject to       Y_1 = measured state                                 (boundary condition)
                     Hermite–Simpson collocation at the n − 1 interval midpoints
                     L_min ≤ Ω_i ≤ L_max, L_min ≤ L_i ≤ L_max for i ≥ 2      (regulator strokes)
                     t_f,min ≤ t_f ≤ t_f,max

Y, Ω and F are those of :mod:`aerobat_drake.control.prediction`. States between knots are the paper's cubic
Hermite polynomials (eq. cubic-lobatto) with F at the knots, Ω is linear between knots; the cubic's
derivative at each interval's midpoint must equal F there, which is the compressed Hermite–Simpson defect

    d_k = Y_{k+1} − Y_k − (h/6)(F_k + 4 F_c + F_{k+1}),
    F_c = F(Y_c, (Ω_k + Ω_{k+1})/2, φ(t_k + h/2)),  Y_c = (Y_k + Y_{k+1})/2 + (h/8)(F_k − F_{k+1}),

with the crank angle φ(t) = φ0 + 2πf t. The term r|Ω − L_nom|² (`command_weight`, not in the paper) makes
the optimum unique where the cost does not depend on a regulator; set it to 0 for the paper's cost.

Two formulations of this one program, each built once and updated per tick (`ControllerConfig.method`):

* "sqp" (default, :class:`CollocationSQP`): sequential quadratic programming. Each iteration linearises
  the defects about the current iterate (F, its Jacobians and, in the first iteration of a tick, its
  second derivatives at the 2n − 1 points, vectorised NumPy), eliminates δY through the linearised
  defects and Y_1 = measured, and lets SNOPT (or IPOPT) solve the quadratic program in δ[Ω, t_f] with
  the exact Hessian of the Lagrangian, the strokes, the t_f bounds and a trust region: cost and
  constraints in C++, loaded with UpdateCoefficients. At convergence an iterate is a KKT point of the
  program; in the loop each tick runs up to `sqp_iterations` from the shifted previous iterate within a
  4 ms wall-time budget (a real-time iteration scheme).
* "nlp" (:class:`CollocationProgram`): the solver iterates on the program itself, the defects one Python
  constraint with analytic gradients (tens of milliseconds per solve: SNOPT evaluates it 15–30 times,
  each evaluation pays for the conversion of 116-variable AutoDiff arrays).

Each tick the controller warm-starts from its previous solution shifted by one period and solves for
the measured state, crank angle φ0, air velocity and references. The output is Ω_1, the command at the
current knot, held until the next tick (L_nom before the first). **Failure policy:** if the solver does
not report success (infeasible, iteration or time limit, numerical trouble; SQP: any of its QPs) or
returns a non-finite command, the controller holds the last good command, counts the failure and logs
it; the simulation never stops because of the controller.

:func:`solve_direct_collocation` is the same problem written with Drake's ``DirectCollocation`` on
:func:`aerobat_drake.control.prediction_system.PredictionSystem_` (the reference for tests and the benchmark baseline).
Solve times of the three on one recorded closed-loop sequence: aerobat_drake.benchmark.controller_solve_times.
A solve holds BLAS to one thread and pauses Python's garbage collector (:func:`_realtime_section`).
"""



import contextlib
import dataclasses
import gc
import logging
import math
import time

import numpy as np
from pydrake.planning import DirectCollocation
from scipy.linalg import lapack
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
from aerobat_drake.control import (
    LENGTHS,
    ModelEvaluation,
    NUM_REGULATORS,
    NUM_STATES,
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

STATISTICS = ("wall_time", "iterations", "status", "cost", "solves", "failures", "horizon", "success", "defect",
              "converged")
"""Entries of the `solve_statistics` output: solve wall time (s); iterations (SQP: quadratic programs
solved; NLP: gradient evaluations of the defect constraint, Drake's solver details report no iteration
count); the (last) solver's status code (SNOPT `info`, IPOPT `status`); the cost J; cumulative solves;
cumulative failures; the optimal t_f (s); 1 if the last solve succeeded, else 0; the largest scaled defect
max_i |d_i|/s_i of its knots; 1 if it passed the optimality test, else 0."""

_STATE_SCALE = np.array([1e-3] * 6 + [0.1] * 6 + [0.1, 0.1] + [1.0] * 3)
"""Typical magnitudes of Y (m, m/s, rad, rad/s): variable scaling and defect-row scaling."""
_COMMAND_SCALE = 1e-3
_HORIZON_SCALE = 1e-4
_QP_HORIZON_SCALE = 1e-2
"""Scale of t_f in the SQP's quadratic programs, s."""
_STROKE_MARGIN = 2e-4
"""m: the SQP's linearised regulator-length strokes within this of a stroke limit enter its first QP."""
_EIGENVALUE_FLOOR = 1e-8
"""Eigenvalues of the SQP's scaled reduced Hessian are floored at this fraction of the largest one."""


def _whitening(hessian: np.ndarray, at_bound: np.ndarray):
    """The QP's Hessian in whitened variables: (T_F, d_B, Q) with σ_F = T_F w_F for the variables F not at
    a bound (`at_bound`: boolean mask), σ_B = d_B ⊙ w_B for the others, and Q the Hessian in w, positive
    definite.

    Q's free block is the identity (T_Fᵀ H_FF T_F = I), its coupling block T_Fᵀ H_FB D_B, its bound block
    D_B H_BB D_B with a unit diagonal: the QP of `hessian` itself where that is positive definite. Near a solution with active bounds the
    program's reduced Hessian is positive definite on the free variables only, and changing it there
    would turn Newton's quadratic convergence into a linear one; so where H is not positive definite,
    H_FF keeps its value if it is (T_F from its Cholesky factor) and otherwise has its eigenvalues replaced
    by their magnitudes (floored at `_EIGENVALUE_FLOOR` of the largest entry of H), the coupling is kept,
    and the bound block becomes the positive Schur complement H_BF H_FF⁻¹ H_FB + diag(|H_BB|) if needed.
    """
    free, bound = np.flatnonzero(~at_bound), np.flatnonzero(at_bound)
    floor = _EIGENVALUE_FLOOR * max(float(np.abs(hessian).max()), 1e-300)
    q = hessian.copy()
    t_free = np.zeros((0, 0))
    if free.size:
        block = hessian[np.ix_(free, free)]
        factor, info = lapack.dpotrf(block, lower=1, clean=1)
        if info == 0:
            t_free = lapack.dtrtri(factor, lower=1)[0].T
        else:
            values, vectors = np.linalg.eigh(block)
            t_free = vectors / np.sqrt(np.maximum(np.abs(values), floor))
        q[np.ix_(free, free)] = np.eye(free.size)
    if bound.size:
        coupling = t_free.T @ hessian[np.ix_(free, bound)]
        q[np.ix_(free, bound)] = coupling
        q[np.ix_(bound, free)] = coupling.T
        schur = hessian[np.ix_(bound, bound)] - coupling.T @ coupling
        if lapack.dpotrf(schur, lower=1)[1] != 0:
            replacement = coupling.T @ coupling
            replacement.flat[::bound.size + 1] += np.maximum(np.abs(np.diagonal(hessian)[bound]), floor)
            q[np.ix_(bound, bound)] = replacement
        # Unit curvature for the variables at a bound too (σ_B = d_B w_B), should the QP release them.
        d_bound = 1.0 / np.sqrt(np.diagonal(q)[bound])
        q[:, bound] *= d_bound
        q[bound, :] *= d_bound[:, None]
    else:
        d_bound = np.zeros(0)
    return t_free, d_bound, q


def _realtime_section():
    """A context factory for a solve: BLAS held to one thread (threadpoolctl, if installed) and Python's
    cyclic garbage collector paused.

    Idle OpenBLAS worker threads spin: on a busy 2-core machine that made the small dense products of a
    solve several times slower. A collection of the older generations inside a solve took up to 80 ms;
    paused, it runs between solves. Without threadpoolctl the solve runs with the process's BLAS setting.
    """
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:
        controller = None
    else:
        controller = ThreadpoolController()

    @contextlib.contextmanager
    def section():
        collecting = gc.isenabled()
        gc.disable()
        try:
            if controller is None:
                yield
            else:
                with controller.limit(limits=1, user_api="blas"):
                    yield
        finally:
            if collecting:
                gc.enable()

    return section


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
        check_interval(f"{path}.horizon_bounds", *self.horizon_bounds, within=(1e-4, 10.0))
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


def knot_times(horizon: float, knots: int) -> np.ndarray:
    """t_k = k·t_f/(n − 1), s."""
    return np.linspace(0.0, horizon, knots)


@dataclasses.dataclass
class HermiteSimpsonLinearization:
    """The defects of a knot sequence and their derivative blocks (SI units; m = n − 1 intervals).

    d_k depends on Y_k, Y_{k+1}, Ω_k, Ω_{k+1} and t_f only: `d_y0`, `d_y1` (m, 17, 17), `d_u0`, `d_u1`
    (m, 17, 6) and `d_tf` (m, 17) are those partial derivatives. The model evaluations at the knots (F, F_Y,
    F_Ω, F_φ) and at the interval midpoints (Y_c, F_c, F_c,Y, F_c,φ) are kept for second derivatives.
    """

    states: np.ndarray
    commands: np.ndarray
    horizon: float
    phases: np.ndarray
    """φ at the knots (n), rad."""
    midpoint_phases: np.ndarray
    """φ at the interval midpoints (m), rad."""
    defects: np.ndarray
    d_y0: np.ndarray
    d_y1: np.ndarray
    d_u0: np.ndarray
    d_u1: np.ndarray
    d_tf: np.ndarray
    f: np.ndarray
    fy: np.ndarray
    fu: np.ndarray
    fphi: np.ndarray
    yc: np.ndarray
    uc: np.ndarray
    fc: np.ndarray
    fcy: np.ndarray
    fcphi: np.ndarray

    def jacobian(self) -> np.ndarray:
        """The defects' derivative (17(n − 1), 23n + 1) with respect to 𝒴 = [Y_1 … Y_n, Ω_1 … Ω_n, t_f]."""
        m, ns = self.defects.shape
        n, nu = m + 1, NUM_REGULATORS
        jac = np.zeros((m, ns, (ns + nu) * n + 1))
        rows = np.arange(m)
        jac_y = jac[:, :, :ns * n].reshape(m, ns, n, ns)
        jac_u = jac[:, :, ns * n:(ns + nu) * n].reshape(m, ns, n, nu)
        jac_y[rows, :, rows, :] = self.d_y0
        jac_y[rows, :, rows + 1, :] = self.d_y1
        jac_u[rows, :, rows, :] = self.d_u0
        jac_u[rows, :, rows + 1, :] = self.d_u1
        jac[:, :, -1] = self.d_tf
        return jac.reshape(m * ns, -1)


def hermite_simpson_linearization(model: PredictionModel, states, commands, horizon: float, phase0: float,
                                  air_velocity_B=None) -> HermiteSimpsonLinearization:
    """The compressed Hermite–Simpson defects (see :func:`hermite_simpson_defects`) with their analytic
    derivative blocks."""
    return _linearize(model, states, commands, horizon, phase0, air_velocity_B, order=1)[0]


def _linearize(model: PredictionModel, states, commands, horizon: float, phase0: float, air_velocity_B,
               order: int) -> tuple[HermiteSimpsonLinearization, ModelEvaluation]:
    """:func:`hermite_simpson_linearization` and the model's evaluation at the n knots and then the n − 1
    midpoints (of `order` 2 for second derivatives)."""
    y = np.asarray(states, dtype=float)
    u = np.asarray(commands, dtype=float)
    n = y.shape[0]
    m = n - 1
    h = horizon / m
    rate = model.phase_rate
    k = np.arange(n)
    kc = k[:-1] + 0.5
    phases, midpoint_phases = phase0 + rate * h * k, phase0 + rate * h * kc
    # The midpoints' lengths are known before F at the knots (dL/dt = L̇ is a state): the length features
    # and the crank-angle maps of all 2n − 1 points in one pass.
    lengths = np.concatenate([y[:, LENGTHS], 0.5 * (y[:-1, LENGTHS] + y[1:, LENGTHS])
                              + (h / 8) * (y[:-1, RATES] - y[1:, RATES])])
    all_phases = np.concatenate([phases, midpoint_phases])
    terms = model.length_and_phase_terms(lengths, all_phases, order)
    # F at the knots gives the midpoint states; then F and its derivatives at all points in one batch.
    f = model.evaluate(y, u, phases, air_velocity_B, 0, terms.rows(slice(0, n))).f
    yc = 0.5 * (y[:-1] + y[1:]) + (h / 8) * (f[:-1] - f[1:])
    uc = 0.5 * (u[:-1] + u[1:])
    points = model.evaluate(np.concatenate([y, yc]), np.concatenate([u, uc]), all_phases, air_velocity_B, order,
                            terms)
    f, fc = points.f[:n], points.f[n:]
    fy, fcy = points.fy[:n], points.fy[n:]
    fphi, fcphi = points.fphi[:n], points.fphi[n:]
    fu = points.fu
    defects = y[1:] - y[:-1] - (h / 6) * (f[:-1] + 4 * fc + f[1:])

    eye = np.eye(NUM_STATES)
    # d/dt_f of F at the knots and of Y_c (through h and through the phases).
    df_dtf = fphi * (rate * k / m)[:, None]
    dyc_dtf = (f[:-1] - f[1:]) / (8 * m) + (h / 8) * (df_dtf[:-1] - df_dtf[1:])
    a0, a1 = fy[:-1], fy[1:]
    # Y_c = (Y_k + Y_{k+1})/2 + (h/8)(F_k − F_{k+1}), so ∂F_c/∂Y_k = F_c,Y (I/2 + (h/8) A_k), etc.
    fcy_a0, fcy_a1 = fcy @ a0, fcy @ a1
    fcy_fu = (h / 8) * (fcy @ fu)
    dfc_dtf = np.einsum("nij,nj->ni", fcy, dyc_dtf) + fcphi * (rate * kc / m)[:, None]
    return HermiteSimpsonLinearization(
        states=y, commands=u, horizon=float(horizon), phases=phases, midpoint_phases=midpoint_phases,
        defects=defects,
        d_y0=-eye - (h / 6) * (a0 + 2 * fcy + (h / 2) * fcy_a0),
        d_y1=eye - (h / 6) * (a1 + 2 * fcy - (h / 2) * fcy_a1),
        d_u0=-(h / 6) * (3 * fu + 4 * fcy_fu),
        d_u1=-(h / 6) * (3 * fu - 4 * fcy_fu),
        d_tf=-(f[:-1] + 4 * fc + f[1:]) / (6 * m) - (h / 6) * (df_dtf[:-1] + 4 * dfc_dtf + df_dtf[1:]),
        f=f, fy=fy, fu=fu, fphi=fphi, yc=yc, uc=uc, fc=fc, fcy=fcy, fcphi=fcphi), points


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
    if jacobian:
        linearization = hermite_simpson_linearization(model, states, commands, horizon, phase0, air_velocity_B)
        return linearization.defects, linearization.jacobian()
    y = np.asarray(states, dtype=float)
    u = np.asarray(commands, dtype=float)
    n = y.shape[0]
    h = horizon / (n - 1)
    k = np.arange(n)
    f = model.derivatives(y, u, phase0 + model.phase_rate * h * k, air_velocity_B)
    yc = 0.5 * (y[:-1] + y[1:]) + (h / 8) * (f[:-1] - f[1:])
    fc = model.derivatives(yc, 0.5 * (u[:-1] + u[1:]), phase0 + model.phase_rate * h * (k[:-1] + 0.5), air_velocity_B)
    return y[1:] - y[:-1] - (h / 6) * (f[:-1] + 4 * fc + f[1:])


def hermite_interpolate(model: PredictionModel, states, commands, horizon: float, phase0: float, times,
                        air_velocity_B=None, derivatives=None):
    """The paper's cubic Hermite interpolant Ỹ(t) and the linear Ω̃(t) at `times` (s, clamped to [0, t_f]).
    `derivatives`: F at the knots (n, 17), if known."""
    y = np.asarray(states, dtype=float)
    u = np.asarray(commands, dtype=float)
    n = y.shape[0]
    h = horizon / (n - 1)
    f = (model.derivatives(y, u, phase0 + model.phase_rate * knot_times(horizon, n), air_velocity_B)
         if derivatives is None else derivatives)
    t = np.clip(np.atleast_1d(np.asarray(times, dtype=float)), 0.0, horizon)
    j = np.minimum((t / h).astype(int), n - 2)
    s = (t - j * h)[:, None] / h
    c0, c1 = y[j], h * f[j]
    c2 = -3 * y[j] - 2 * h * f[j] + 3 * y[j + 1] - h * f[j + 1]
    c3 = 2 * y[j] + h * f[j] - 2 * y[j + 1] + h * f[j + 1]
    y_t = c0 + c1 * s + c2 * s**2 + c3 * s**3
    u_t = u[j] + s * (u[j + 1] - u[j])
    return y_t, u_t


def _runge_kutta_step(model: PredictionModel, state, command, phase: float, steps, air_velocity_B=None,
                      derivative=None) -> np.ndarray:
    """Y after one classical Runge–Kutta step of each length in `steps` (s) from `state` (17) at crank angle
    `phase` (rad) with Ω = `command` held: (len(steps), 17). The steps are taken side by side (batched);
    `derivative`: F at the start (17), if known."""
    dt = np.asarray(steps, dtype=float)[:, None]
    y = np.tile(np.asarray(state, dtype=float), (dt.shape[0], 1))
    u = np.tile(np.asarray(command, dtype=float), (dt.shape[0], 1))
    rate = model.phase_rate
    k1 = (model.derivatives(y, u, phase + 0 * dt[:, 0], air_velocity_B) if derivative is None
          else np.tile(derivative, (dt.shape[0], 1)))
    k2 = model.derivatives(y + 0.5 * dt * k1, u, phase + 0.5 * rate * dt[:, 0], air_velocity_B)
    k3 = model.derivatives(y + 0.5 * dt * k2, u, phase + 0.5 * rate * dt[:, 0], air_velocity_B)
    k4 = model.derivatives(y + dt * k3, u, phase + rate * dt[:, 0], air_velocity_B)
    return y + (dt / 6) * (k1 + 2 * k2 + 2 * k3 + k4)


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
    iterations: int
    """SQP: quadratic programs solved. NLP: gradient evaluations of the defect constraint (Drake's solver
    details report no iteration count; SNOPT evaluates once per major iteration and line-search step)."""
    solver: str
    result: MathematicalProgramResult | None = None
    """The (last) solver result."""
    defect: float = math.nan
    """max_i |d_i|/s_i of the returned knots (s: the typical magnitudes of Y)."""
    converged: bool = False
    """The solver's optimality test passed (NLP: = success; SQP: defects and last step within tolerance)."""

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


class _HorizonProgram:
    """What both formulations share: the model, config and solver, guesses, the cost J and the defects of a
    knot sequence."""

    def __init__(self, model: PredictionModel, config: ControllerConfig, solver: str | None):
        config.validate("controller")
        self.model = model
        self.config = config
        self.knots = config.knots
        self.solver_name = solver or config.solver
        check_choice("solver", self.solver_name, ("snopt", "ipopt"))
        self.solver = SnoptSolver() if self.solver_name == "snopt" else IpoptSolver()
        if not self.solver.available():
            raise RuntimeError(f"the {self.solver_name} solver is not available in this Drake build")
        self._realtime = _realtime_section()

    def tracking_cost(self, states, commands, reference) -> float:
        """J = Σ_i (z_i − z_ref)ᵀ C (z_i − z_ref) + r Σ_i |Ω_i − L_nom|² of knots (n, 17) and commands (n, 6)."""
        z_ref = np.zeros(NUM_TRACKED)
        z_ref[:2] = reference
        error = np.asarray(states)[:, TRACKED] - z_ref
        command = np.asarray(commands) - self.model.lengths_nominal
        return float(np.sum(np.asarray(self.config.weights) * error**2) + self.config.command_weight * np.sum(command**2))

    def scaled_defect(self, x, phase0: float, air_velocity_B=None) -> float:
        """max_i |d_i|/s_i of a decision vector 𝒴 (s: the typical magnitudes of Y)."""
        n, ns, nu = self.knots, NUM_STATES, NUM_REGULATORS
        x = np.asarray(x, dtype=float)
        d = hermite_simpson_defects(self.model, x[:ns * n].reshape(n, ns), x[ns * n:(ns + nu) * n].reshape(n, nu),
                                    float(x[-1]), phase0, air_velocity_B)
        return float(np.max(np.abs(d / _STATE_SCALE)))

    def constant_guess(self, initial_state) -> np.ndarray:
        """𝒴 with every knot at `initial_state`, Ω = L_nom and t_f at the middle of its bounds."""
        n = self.knots
        y0 = np.asarray(initial_state, dtype=float)
        return np.concatenate([np.tile(y0, n), np.tile(self.model.lengths_nominal, n),
                               [0.5 * sum(self.config.horizon_bounds)]])

    def shifted_guess(self, previous, shift: float, initial_state, phase0_previous: float,
                      air_velocity_B=None) -> np.ndarray:
        """A warm start: the previous solution's Hermite interpolant resampled from t = `shift` (s) on.

        The new knots are at shift + k·h_prev; beyond the previous t_f the state is extrapolated by a
        classical Runge–Kutta step of F from the previous last knot with its command held. Y_1 is replaced
        by the measured state and Ω and the lengths are clamped to the strokes.
        """
        n, ns, nu = self.knots, NUM_STATES, NUM_REGULATORS
        y_prev = previous[:ns * n].reshape(n, ns)
        u_prev = previous[ns * n:(ns + nu) * n].reshape(n, nu)
        tf = float(previous[-1])
        times = shift + knot_times(tf, n)
        f = self.model.derivatives(y_prev, u_prev, phase0_previous + self.model.phase_rate * knot_times(tf, n),
                                   air_velocity_B)
        y, u = hermite_interpolate(self.model, y_prev, u_prev, tf, phase0_previous, times, air_velocity_B, f)
        beyond = np.flatnonzero(times > tf)
        if beyond.size:
            y[beyond] = _runge_kutta_step(self.model, y_prev[-1], u_prev[-1], phase0_previous + self.model.phase_rate * tf,
                                          times[beyond] - tf, air_velocity_B, f[-1])
        y[0] = initial_state
        y[1:, LENGTHS] = np.clip(y[1:, LENGTHS], self.model.lengths_min, self.model.lengths_max)
        u = np.clip(u, self.model.lengths_min, self.model.lengths_max)
        tf = float(np.clip(tf, *self.config.horizon_bounds))
        return np.concatenate([y.ravel(), u.ravel(), [tf]])



class CollocationProgram(_HorizonProgram):
    """The Hermite–Simpson MathematicalProgram, built once; :meth:`solve` updates it and solves.

    Attributes kept for inspection: `prog`, `states` (n, 17) and `commands` (n, 6) decision-variable
    arrays, `horizon` (t_f), and the bindings `initial_state`, `defects`, `state_strokes`,
    `command_strokes`, `horizon_bounds`, `tracking_cost`, `command_cost`.
    """

    def __init__(self, model: PredictionModel, config: ControllerConfig = ControllerConfig(), solver: str | None = None):
        super().__init__(model, config, solver)
        self.options = _solver_options(config)
        n = self.knots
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
        with self._realtime():
            result = self.solver.Solve(self.prog, np.asarray(guess, dtype=float), self.options)
        wall = time.perf_counter() - start
        y, u, tf = self._unpack(result.GetSolution(self.variables))
        success = bool(result.is_success())
        return CollocationSolution(
            states=y.copy(), commands=u.copy(), horizon=float(tf), success=success,
            status=_solver_status(result), cost=float(result.get_optimal_cost()), wall_time=wall,
            iterations=self.evaluations, solver=self.solver_name, result=result,
            defect=self.scaled_defect(result.GetSolution(self.variables), phase0, air_velocity_B), converged=success)


class CollocationSQP(_HorizonProgram):
    """The same program solved by sequential quadratic programming, for a real 200 Hz budget.

    Each iteration linearises the Hermite–Simpson defects about the current iterate 𝒴̄ (one vectorised
    evaluation of F and its Jacobians at the knots and midpoints, :func:`_linearize`) and solves the
    quadratic program

        minimise    ∇Jᵀδ + ½ δᵀ ∇²ℒ δ
        subject to  d(𝒴̄) + ∂d/∂𝒴 δ = 0,   Y_1 = measured state,   the strokes,   the t_f bounds,
                    |δΩ_i| ≤ ΔΩ, |δt_f| ≤ Δt_f                      (trust region, `sqp_step_limits`)

    with ℒ = J + λᵀd the program's Lagrangian: λ from the adjoint equations ∂ℒ/∂Y_i = 0 at 𝒴̄, ∇²ℒ exact
    (second derivatives of F through the knots, the midpoint states and the crank phases of t_f,
    :meth:`_lagrangian_hessian`) in the first `sqp_exact_hessian_iterations` of a warm solve and then held,
    made positive definite where it is not (:func:`_whitening`). The linearised defects determine δY
    from δ𝒫 = δ[Ω_1 … Ω_n, t_f] knot by knot ("condensing", :meth:`_directions`), so the QP has the n·6 + 1
    variables of δ𝒫 (scaled, and whitened where they are off their bounds: :meth:`_solve_step`), their
    bounds and the linearised regulator-length strokes of Y_2 … Y_n: cost and constraints all evaluated in
    C++ by SNOPT or IPOPT, no Python callbacks; the program is built once and each iteration updates it
    (UpdateCoefficients, set_bounds). An iterate whose defects vanish and whose QP step is zero is a KKT
    point of the program of :class:`CollocationProgram` (tests/test_controller.py compares it with that
    program's optimum and Drake's DirectCollocation's).

    In the loop (a real-time iteration): up to `sqp_iterations` per tick from the shifted previous iterate,
    stopped early at convergence or by `sqp_time_budget`; the command is that of the last iterate.

    Attributes kept for inspection: `prog` and its variables `step` (w) and bindings `bounds`,
    `free_bounds`, `state_strokes` and `cost` (their content is that of the last QP).
    """

    def __init__(self, model: PredictionModel, config: ControllerConfig = ControllerConfig(), solver: str | None = None):
        super().__init__(model, config, solver)
        n = self.knots
        ns, nu = NUM_STATES, NUM_REGULATORS
        self._np = nu * n + 1  # 𝒫 = [Ω_1 … Ω_n, t_f]
        self._scale = np.concatenate([np.full(nu * n, _COMMAND_SCALE), [_QP_HORIZON_SCALE]])
        prog = self.prog = MathematicalProgram()
        # The QP's variables w: the step of 𝒫 in the units of its scale s (Ω in mm, t_f in 10 ms: IPOPT
        # ignores Drake's variable scaling), whitened where free (_solve_step); their bounds are updated
        # per QP, and so are the rows of the linear constraints (Drake keeps no constraint without rows:
        # they start with one empty row).
        self.step = prog.NewContinuousVariables(self._np, "w")
        self.bounds = prog.AddBoundingBoxConstraint(np.full(self._np, -np.inf), np.full(self._np, np.inf), self.step)
        self.bounds.evaluator().set_description("strokes and horizon bounds of the variables at a bound")
        self.free_bounds = prog.AddLinearConstraint(np.zeros((1, self._np)), [-np.inf], [np.inf], self.step)
        self.free_bounds.evaluator().set_description("strokes and horizon bounds of the free variables")
        self.state_strokes = prog.AddLinearConstraint(np.zeros((1, self._np)), [-np.inf], [np.inf], self.step)
        self.state_strokes.evaluator().set_description("regulator_length_strokes (linearised)")
        self.cost = prog.AddQuadraticCost(np.eye(self._np), np.zeros(self._np), 0.0, self.step, is_convex=True)
        self.cost.evaluator().set_description("quadratic model of the Lagrangian along the linearised defects")
        self.options = _solver_options(config)
        self.options.SetOption(SnoptSolver.id(), "Scale option", 0)  # the QP is scaled already
        self.options.SetOption(SnoptSolver.id(), "Major print level", 0)
        self.options.SetOption(SnoptSolver.id(), "Minor print level", 0)
        self._zero = np.zeros(self._np)
        self._curvature_time = 0.0  # wall time of the last Hessian evaluation (for the time budget only)
        limits = np.asarray(config.sqp_step_limits, dtype=float)
        self._step_limit = np.concatenate([np.full(nu * n, limits[0]), [limits[1]]]) / self._scale
        self._weights = np.asarray(config.weights, dtype=float)
        self._length_min, self._length_max = np.tile(model.lengths_min, n - 1), np.tile(model.lengths_max, n - 1)
        self._lower = np.concatenate([np.tile(model.lengths_min, n), [config.horizon_bounds[0]]])
        self._upper = np.concatenate([np.tile(model.lengths_max, n), [config.horizon_bounds[1]]])
        # Directions: δ𝒫 (n·6 + 1 columns) and the offset of δY forced by the defects and Y_1 (last column).
        k = self._np + 1
        self._du = np.zeros((n, nu, k))
        for i in range(n):
            self._du[i, :, nu * i:nu * (i + 1)] = np.eye(nu)
        self._dt = np.zeros(k)
        self._dt[self._np - 1] = 1.0
        self._fu_du = model.evaluate(np.zeros((1, ns)), np.zeros((1, nu)), [0.0], order=1).fu @ self._du
        self._command_hessian = np.zeros((k, k))
        self._command_hessian[:nu * n, :nu * n] = 2 * config.command_weight * np.eye(nu * n)

    # ---- one iteration ----

    def _directions(self, lin: HermiteSimpsonLinearization, initial_state):
        """δY_i = D_i [δ𝒫; 1] along the linearised defects with δY_1 = Y_1,measured − Ȳ_1: (n, 17, n·6 + 2)."""
        n, nu, np_ = self.knots, NUM_REGULATORS, self._np
        m = n - 1
        b_inverse = np.linalg.inv(lin.d_y1)
        g = np.zeros((m, NUM_STATES, np_ + 1))
        g_u = g[:, :, :nu * n].reshape(m, NUM_STATES, n, nu)
        intervals = np.arange(m)
        g_u[intervals, :, intervals] = lin.d_u0
        g_u[intervals, :, intervals + 1] = lin.d_u1
        g[:, :, np_ - 1] = lin.d_tf
        g[:, :, np_] = lin.defects
        g = b_inverse @ g
        a = b_inverse @ lin.d_y0
        directions = np.zeros((n, NUM_STATES, np_ + 1))
        directions[0, :, np_] = np.asarray(initial_state, dtype=float) - lin.states[0]
        for i in range(m):
            directions[i + 1] = -(a[i] @ directions[i] + g[i])
        return directions, b_inverse

    def _multipliers(self, lin: HermiteSimpsonLinearization, b_inverse, gradient_y):
        """λ of the defects from the adjoint equations ∂J/∂Y_i + Σ_k (∂d_k/∂Y_i)ᵀ λ_k = 0, i = 2 … n."""
        m = self.knots - 1
        multipliers = np.empty((m, NUM_STATES))
        rhs = gradient_y[m]
        for i in range(m - 1, -1, -1):
            multipliers[i] = -b_inverse[i].T @ rhs
            if i:
                rhs = gradient_y[i] + lin.d_y0[i].T @ multipliers[i]
        return multipliers

    def _lagrangian_hessian(self, lin: HermiteSimpsonLinearization, evaluations, directions, multipliers):
        """∇²(λᵀd) along the directions (n·6 + 2)² (the second-order chain rule through the knots, the
        midpoint states Y_c and the phases φ_k = φ0 + 2πf k t_f/(n − 1))."""
        n = self.knots
        m = n - 1
        h = lin.horizon / m
        rate = self.model.phase_rate
        dt = self._dt
        knot_phase = rate * np.arange(n) / m  # ∂φ_k/∂t_f
        mid_phase = rate * (np.arange(m) + 0.5) / m
        df = lin.fy @ directions + self._fu_du + (lin.fphi * knot_phase[:, None])[:, :, None] * dt
        dyc = (0.5 * (directions[:-1] + directions[1:]) + (h / 8) * (df[:-1] - df[1:])
               + ((lin.f[:-1] - lin.f[1:]) / (8 * m))[:, :, None] * dt)
        dfc = (lin.fcy @ dyc + 0.5 * (self._fu_du[:-1] + self._fu_du[1:])
               + (lin.fcphi * mid_phase[:, None])[:, :, None] * dt)
        # d_k = Y_{k+1} − Y_k − (h/6)(F_k + 4F_c + F_{k+1}), Y_c = (Y_k + Y_{k+1})/2 + (h/8)(F_k − F_{k+1}):
        # weights of ∇²F at the knots and midpoints, and the rank-2 terms of h = t_f/(n − 1).
        knot_sum = np.zeros((n, NUM_STATES))
        knot_sum[:-1] += multipliers
        knot_sum[1:] += multipliers
        nu_c = np.einsum("kij,ki->kj", lin.fcy, multipliers)  # F_c,Yᵀ λ_k
        knot_weights = -(h / 6) * knot_sum
        knot_weights[:-1] -= (h * h / 12) * nu_c
        knot_weights[1:] += (h * h / 12) * nu_c
        k = dt.size
        w_knots = np.concatenate([directions, (knot_phase[:, None] * dt)[:, None, :]], axis=1)
        w_mid = np.concatenate([dyc, (mid_phase[:, None] * dt)[:, None, :]], axis=1)
        w_points = np.concatenate([w_knots, w_mid])
        weighted = evaluations.weighted_hessians(np.concatenate([knot_weights, -(4 * h / 6) * multipliers]))
        hessian = w_points.reshape(-1, k).T @ (weighted @ w_points).reshape(-1, k)
        a = (np.einsum("ni,nik->k", knot_sum, df) / 6 + (4 / 6) * np.einsum("ji,jik->k", multipliers, dfc)
             + (h / 12) * np.einsum("ji,jik->k", nu_c, df[:-1] - df[1:]))
        hessian -= (np.outer(dt, a) + np.outer(a, dt)) / m
        return hessian

    def _solve_step(self, h, g, at_bound, lower, upper, length_rows, length_offsets):
        """The QP for the scaled step σ: min ½σᵀHσ + gᵀσ within [lower, upper] ∩ the step limits, with the
        linearised lengths `length_offsets` + `length_rows` σ (m) within their strokes. Returns (σ, the
        solver's result).

        Its variables are w = [T_F⁻¹σ_F, σ_B/d_B] (:func:`_whitening`, which also makes H positive definite):
        the variables F not at a bound are whitened (an identity Hessian block, which the solvers'
        quasi-Newton methods start from: Drake passes them no Hessian, and the free block is where Newton's
        step lives), the variables B at a bound keep their bounds as simple bounds (SNOPT holds them
        nonbasic). The free variables' bounds are linear constraints on w, and so are the lengths' strokes:
        those within `_STROKE_MARGIN` of a stroke at the start, and all of them if the solution violates
        one (then solved again).
        """
        free, bound = np.flatnonzero(~at_bound), np.flatnonzero(at_bound)
        lower = np.maximum(lower, -self._step_limit)
        upper = np.minimum(upper, self._step_limit)
        t_free, d_bound, q = _whitening(h, at_bound)
        linear = g.copy()
        linear[free] = t_free.T @ g[free]
        linear[bound] *= d_bound
        self.cost.evaluator().UpdateCoefficients(q, linear, 0.0, is_convex=True)
        scale = np.ones(h.shape[0])
        scale[bound] = d_bound
        self.bounds.evaluator().set_bounds(np.where(at_bound, lower / scale, -np.inf),
                                           np.where(at_bound, upper / scale, np.inf))
        free_rows = np.zeros((free.size, h.shape[0]))
        free_rows[:, free] = t_free
        self.free_bounds.evaluator().UpdateCoefficients(free_rows, lower[free], upper[free])
        rows = length_rows.copy()
        rows[:, free] = length_rows[:, free] @ t_free
        rows[:, bound] *= d_bound
        low = self._length_min - length_offsets
        high = self._length_max - length_offsets
        selected = (low > -_STROKE_MARGIN) | (high < _STROKE_MARGIN)
        while True:
            self.state_strokes.evaluator().UpdateCoefficients(rows[selected] / _COMMAND_SCALE,
                                                              low[selected] / _COMMAND_SCALE,
                                                              high[selected] / _COMMAND_SCALE)
            result = self.solver.Solve(self.prog, self._zero, self.options)
            w = result.get_x_val()  # (the program's only variables are w)
            lengths = rows @ w
            violated = ~selected & ((lengths < low - 1e-9) | (lengths > high + 1e-9))
            if not (result.is_success() and np.any(violated)):
                w[free] = t_free @ w[free]
                w[bound] *= d_bound
                return w, result
            selected[:] = True

    def iterate(self, x, initial_state, phase0: float, z_ref, air_velocity_B=None, curvature=None):
        """One SQP iteration from 𝒴̄ = `x`.

        `curvature` is the constraint part of the reduced Hessian ∇²(λᵀd) (in 𝒫) of an earlier iteration
        to use instead of evaluating it at `x` (None: evaluate it; held, its coupling with the step that
        corrects the defects is dropped).

        Returns (the new iterate, the defects at `x` scaled by the typical magnitudes of Y, the scaled step
        max|δ𝒫_i|/s_i, the QP's result, the curvature used).
        """
        model, n, np_ = self.model, self.knots, self._np
        ns, nu = NUM_STATES, NUM_REGULATORS
        y = x[:ns * n].reshape(n, ns)
        u = x[ns * n:(ns + nu) * n].reshape(n, nu)
        lin, evaluations = _linearize(model, y, u, float(x[-1]), phase0, air_velocity_B,
                                      order=2 if curvature is None else 1)
        directions, b_inverse = self._directions(lin, initial_state)
        tracked = directions[:, TRACKED, :]
        error = y[:, TRACKED] - z_ref
        gradient_z = 2 * self._weights * error
        if curvature is None:
            began = time.perf_counter()
            gradient_y = np.zeros((n, ns))
            gradient_y[:, TRACKED] = gradient_z
            multipliers = self._multipliers(lin, b_inverse, gradient_y)
            hessian = self._lagrangian_hessian(lin, evaluations, directions, multipliers)
            curvature = hessian[:np_, :np_].copy()
            self._curvature_time = time.perf_counter() - began
        else:
            hessian = np.zeros((np_ + 1, np_ + 1))
            hessian[:np_, :np_] = curvature
        root = np.sqrt(2 * self._weights)[None, :, None] * tracked
        hessian += root.reshape(-1, np_ + 1).T @ root.reshape(-1, np_ + 1) + self._command_hessian
        gradient = np.einsum("ni,nik->k", gradient_z, tracked)
        gradient[:nu * n] += 2 * self.config.command_weight * (u - model.lengths_nominal).ravel()
        # The QP in 𝒫: ½ δ𝒫ᵀ H δ𝒫 + gᵀ δ𝒫 (the offset column enters g) with H made positive definite.
        s = self._scale
        p = x[ns * n:]
        linear = gradient[:np_] + hessian[:np_, np_]
        at_bound = (p <= self._lower + 1e-6 * s) | (p >= self._upper - 1e-6 * s)
        h = hessian[:np_, :np_] * s[:, None] * s[None, :]
        step, result = self._solve_step(h, linear * s, at_bound, (self._lower - p) / s, (self._upper - p) / s,
                                        directions[1:, LENGTHS, :np_].reshape(-1, np_) * s,
                                        (y[1:, LENGTHS] + directions[1:, LENGTHS, np_]).ravel())
        step = step * s
        states = y + directions[:, :, np_] + directions[:, :, :np_] @ step
        x_new = np.concatenate([states.ravel(), p + step])
        defect = float(np.max(np.abs(lin.defects / _STATE_SCALE)))
        return x_new, defect, float(np.max(np.abs(step / s))), result, curvature

    # ---- the solve ----

    def solve(self, initial_state, phase0: float, reference, air_velocity_B=None, guess=None,
              max_iterations: int | None = None) -> CollocationSolution:
        """Iterates from `guess` (𝒴; the constant guess if None) until the scaled defects and the scaled
        step are within `config.sqp_defect_tolerance` and `config.sqp_step_tolerance` (then the iterate is
        a KKT point of the program: `converged`), for at most `max_iterations` (default:
        `config.sqp_iterations` from a guess, `config.sqp_cold_start_iterations` from the constant guess)
        or, from a guess, until `config.sqp_time_budget` would be exceeded.

        The solution succeeds when every QP did and the iterate is finite (a real-time iteration: the
        iterate after the last QP, whose linearised defects vanish, is used). `defect` is the largest scaled
        defect at the last linearisation, one QP step before the returned iterate.
        """
        config = self.config
        y0 = np.asarray(initial_state, dtype=float)
        z_ref = np.zeros(NUM_TRACKED)
        z_ref[:2] = reference
        if max_iterations is None:
            max_iterations = config.sqp_iterations if guess is not None else config.sqp_cold_start_iterations
        x = np.array(self.constant_guess(y0) if guess is None else guess, dtype=float)
        x[:NUM_STATES] = y0
        exact = max_iterations if guess is None else config.sqp_exact_hessian_iterations
        budget = config.sqp_time_budget if guess is not None else 0.0  # a cold start runs once, to convergence
        ok, converged, iterations, status, defect, result, curvature = True, False, 0, 0, math.inf, None, None
        start = time.perf_counter()
        with self._realtime():
            while iterations < max_iterations:
                began = time.perf_counter()
                try:
                    x_new, defect, step, result, held = self.iterate(x, y0, phase0, z_ref, air_velocity_B,
                                                                     None if iterations < exact else curvature)
                    curvature = held
                    curvature_time = self._curvature_time
                except (ValueError, np.linalg.LinAlgError) as e:
                    _log.warning("collocation SQP: iteration %d failed: %s", iterations + 1, e)
                    ok = False
                    break
                iterations += 1
                status = _solver_status(result)
                if not (result.is_success() and np.all(np.isfinite(x_new))):
                    ok = False
                    break
                x = x_new
                if defect <= config.sqp_defect_tolerance and step <= config.sqp_step_tolerance:
                    converged = True
                    break
                now = time.perf_counter()
                # The next iteration costs about as much as this one, less the Hessian if it is held.
                spent = now - began
                estimate = spent - (curvature_time if iterations + 1 > exact else 0.0)
                if budget > 0 and now - start + estimate > budget:
                    break
        wall = time.perf_counter() - start
        n, ns, nu = self.knots, NUM_STATES, NUM_REGULATORS
        states, commands, horizon = x[:ns * n].reshape(n, ns), x[ns * n:(ns + nu) * n].reshape(n, nu), float(x[-1])
        return CollocationSolution(
            states=states, commands=commands, horizon=horizon, success=ok and iterations > 0, status=status,
            cost=self.tracking_cost(states, commands, reference), wall_time=wall, iterations=iterations,
            solver=f"sqp-{self.solver_name}", result=result, defect=defect, converged=converged)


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
    success = bool(result.is_success())
    return CollocationSolution(states, commands, horizon, success, _solver_status(result),
                               float(result.get_optimal_cost()), wall, 0, f"dircol-{name}", result, converged=success)


class CollocationController(LeafSystem):
    """The collocation controller: a periodic discrete update that solves the collocation program
    (:class:`CollocationSQP` by default, :class:`CollocationProgram` with `method: nlp`).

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
        solve_statistics (10): see :data:`STATISTICS`.

    Discrete state groups: the command (6), the warm start 𝒴 with its crank angle [𝒴, φ0, valid] and the
    statistics. A Simulator can therefore be reset and a Context cloned.

    The warm start is the last solution (SQP: the last iterate, even one whose defects are not yet within
    tolerance, so that a cold start keeps converging over the next ticks; NLP: the last successful
    solution), shifted by one period.
    """

    def __init__(self, model: PredictionModel, config: ControllerConfig = ControllerConfig()):
        LeafSystem.__init__(self)
        config.validate("controller")
        self.model = model
        self.config = config
        self.program = (CollocationSQP if config.method == "sqp" else CollocationProgram)(model, config)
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
        solution = None
        if np.all(np.isfinite(y0)):
            try:
                with program._realtime():
                    guess = None
                    if warm[-1] > 0.5:
                        guess = program.shifted_guess(warm[:self._num_decisions], self.config.period, y0, warm[-2],
                                                      air)
                    solution = program.solve(y0, phase0, reference, air, guess)
            except (RuntimeError, ValueError) as e:  # a solver that throws is a failure, not a crash
                _log.warning("collocation controller: solve raised at t = %.4f s: %s", context.get_time(), e)
        finite = solution is not None and bool(np.all(np.isfinite(solution.decision_vector)))
        ok = finite and solution.success
        stats[STATISTICS.index("solves")] += 1
        if ok:
            discrete_state.get_mutable_vector(self._command_index).SetFromVector(solution.commands[0])
        else:
            stats[STATISTICS.index("failures")] += 1
            _log.warning("collocation controller: solve failed at t = %.4f s (status %s, defect %s); holding the "
                         "last command", context.get_time(), None if solution is None else solution.status,
                         None if solution is None else f"{solution.defect:.3g}")
        if finite and (ok or self.config.method == "sqp"):
            discrete_state.get_mutable_vector(self._warm_index).SetFromVector(
                np.concatenate([solution.decision_vector, [phase0, 1.0]]))
        if solution is not None:
            for name, value in (("wall_time", solution.wall_time), ("iterations", solution.iterations),
                                ("status", solution.status), ("cost", solution.cost), ("horizon", solution.horizon),
                                ("defect", solution.defect), ("converged", float(solution.converged))):
                stats[STATISTICS.index(name)] = value
        stats[STATISTICS.index("success")] = 1.0 if ok else 0.0
        discrete_state.get_mutable_vector(self._stats_index).SetFromVector(stats)
