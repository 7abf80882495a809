"""Σ_Aero: indicial unsteady aerodynamics (Wagner function + Prandtl lifting line) as a LeafSystem.

The wings are cut into spanwise strips (16 on the robot: per wing 2 on the humerus, 6 on the radius).
`IndicialAero` reads the bodies' poses and spatial velocities, like Drake's `multibody::Wing` (from a
MultibodyPlant, or from prescribed_motion.PrescribedBodyMotion for a wing without a plant), and returns one
`ExternallyAppliedSpatialForce` per body that carries strips.

Per strip i (chord c, width Δy, quarter-chord point Q, unit vectors e_c chordwise to the leading edge,
e_s along the span, e_n the wing normal; all fixed in the strip's body):

* air-relative velocity v = v_WQ − v_wind, its components u_c = v·e_c and u_n = v·e_n (the spanwise
  component is dropped, strip theory); speed U = √(u_c² + u_n²); angle of attack α = atan2(−u_n, u_c) in
  (−π, π] (α > 0: the air meets the wing from its −e_n side, i.e. from below on a level wing moving
  forward).
* flow from the trailing edge (|α| > π/2) is treated as a reversed flat membrane: the drag and every
  lift law but "normal_velocity" use α_w = α − π·round(α/π) ∈ [−π/2, π/2] (the membrane is fore-aft
  symmetric in this model), so that reversing the air-relative velocity reverses the whole force.
* the high-α model (`AeroConfig.high_alpha_model`) gives the quasi-steady 2-D lift coefficient c_qs;
  the circulatory model is driven by the equivalent angle α̂ = c_qs/a0:
    "normal_velocity"  c_qs = a0·sin α, i.e. α̂ = −u_n/U   (default: the Aerobat group's law, the paper's
                  model. Their Wagner/lifting-line code drives each strip's circulation with the normal
                  velocity over the speed, w/U, rather than with an angle, so its quasi-steady lift is
                  a0 sin α ⟂ v. It is unphysical away from small α: bounded by a0 but largest broadside
                  (C_L = 2π at α = 90°, where a plate makes no lift), and, being a function of the normal
                  velocity alone, it is not reversed with the flow (α → α + π leaves the lift force as
                  it is) — as in the group's code, which does not treat reversed flow. It is continuous
                  at |α| = 90°, where the α_w laws jump.)
    "linear"      c_qs = a0·α_w                         (classical, unbounded: 2πα at α = 80° is 8.8)
    "limited"     c_qs = clip(a0·α_w, ±cl_max)          (attached flow up to the stall angle cl_max/a0)
    "flat_plate"  c_qs = cl_max·sin 2α_w                (flat plate; cl_max = a0/2 is C_N = 2π sin α)
    "fitted"      c_qs = sign(α_w)·(k0 + k1 sin(k2|α_w| + k3))  (the group's fit to revolving-wing data,
                  valid for 0..90°, extended to α < 0 by odd symmetry; it jumps by 2·0.027 at α = 0)
* Wagner lag states x1, x2 (R. T. Jones' two exponentials, textbook form, reduced time s = 2Ut/c):
      ẋ_k = (2 b_k / c)·(−U·x_k + A_k·(U·α̂ − w)),   α_e = φ0·(α̂ − w/U) + x1 + x2,   φ0 = 1 − A1 − A2,
  so a step in α̂ at constant U gives α_e = α̂·φ(s) with φ(s) = 1 − A1 e^(−b1 s) − A2 e^(−b2 s).
  With `unsteady = False` the amplitudes are zero (φ ≡ 1, quasi-steady) and the states stay at zero.
* Prandtl lifting line couples the strips through the Fourier series of the circulation,
  Γ(θ) = Σ_n G_n sin nθ over the whole span (n = 1..`fourier_terms`, odd and even terms, so asymmetric
  loads are allowed), θ the strip's Glauert angle arccos(2y/b), with downwash
  w(θ) = Σ_n n G_n sin nθ / (2b sin θ). Each strip requires Γ_i = ½ a0 c_i U_i α_e,i, i.e.
      Σ_n [2 sin nθ_i / (a0 c_i) + φ0 n sin nθ_i / (2b sin θ_i)] G_n = U_i (φ0 α̂_i + x1_i + x2_i),
  solved for G (exactly when `fourier_terms` equals the number of strips, else least squares).
  **Choice: the lifting line is algebraic, solved at each evaluation, not carried in ξ.** It is an
  instantaneous (steady, far-wake) relation with no dynamics of its own; all the flow's memory is in the
  Wagner states, which it feeds with the downwash. Carrying G in ξ would need an invented time constant
  (or a DAE) and a stiff ODE. Because the Glauert angles and chords are fixed, the solve is a constant
  matrix (its pseudo-inverse is computed once at construction), so it costs one matrix–vector product.
  The downwash is computed from the actual circulation Γ and reduces the strip's lift by a0·w/U
  (the attached-flow slope) for every high-α model. With `lifting_line = False` each strip is 2-D.
  Classical lifting line over-predicts the lift of wings with aspect ratio below about 4; the Aerobat's
  wing has AR ≈ 3.6. It also assumes the fixed planform of the extended wing (its Glauert
  angles, span 0.414 m) while the real wing folds on the upstroke [A].
* force at Q: lift ρ·U·Γ·Δy perpendicular to v in the chord–normal plane, along
  e_L = (−u_n e_c + u_c e_n)/U; drag ½ρU²·c·Δy·C_D(|α_w|) along −v, with the quasi-steady fit
  C_D = d0 − d1 cos(d2|α| + d3) (fit in degrees, `drag_fit`). No induced drag from the tilt of the lift
  by the downwash, no added mass (the options below). Both vanish at U = 0 without any division by U.

Options beyond the paper's model (`AeroConfig`; all off by default, and then the same kernels run as before):

* `added_mass`: the non-circulatory (apparent-mass) loads of each strip as a 2-D flat plate, of its
  mid-chord point M (a quarter chord behind Q): with m = ρπc²Δy/4 and the air's apparent normal momentum
  m u_n,M e_n,
      F = −d(m u_n,M e_n)/dt = −m du_n,M/dt e_n − m u_n,M (ω_c e_a − q e_c)   at M,
      M_M = −m (c/4) u_c q − m (c²/32) dq/dt   about e_a = e_c × e_n,
  q = ω·e_a the strip's pitch rate (nose up positive), ω_c = ω·e_c its rate about its chord (flapping).
  The normal force and the moment are Theodorsen's (1935) L_nc and M_nc about the mid-chord
  (du_n,M/dt is Theodorsen's ḧ + Uα̇ − baα̈); the rest, the turning of the momentum with the strip, is second order in his
  small motions but keeps the force of a flapping strip of zero mean over a cycle (the momentum is
  periodic): without it a strip at r flapping by θ(t) would get a mean −m r ⟨θ̇² sin θ⟩ along its normal,
  on the robot's wings (strokes not centred on the chord axis) +0.27 N of lift at 2 m/s, about the weight.
  The accelerations depend on the plant's accelerations, which depend on these forces: an algebraic loop
  in the Diagram. It is broken by the plant step: the accelerations are the backward differences of the
  strips' mid-chord velocities and pitch rates over the last step, kept as discrete state after ξ (so the
  force the plant applies over a step is that of the step before, one step, 1e-4 s, late); this needs the
  stepped lag states (a time step). The delayed force −m a_(k−1) against a mass M's own inertia gives
  a_k = (F − m a_(k−1))/M, which converges to the implicit a = F/(M + m) as long as m/M < 1 for every mode
  it excites (tests/test_added_mass.py: a plate falling broadside): 3.6 g of air a wing against its
  5.4 g (the humerus's strips 1.45 g against its 1.7 g, but it moves only with the linkage and the body).
* `three_quarter_chord`: the strip's air-relative velocity (for α, U and the circulation) taken at its
  three-quarter-chord point, a half chord behind Q, instead of at Q: thin-airfoil theory's boundary
  condition (Pistolesi; Theodorsen's circulatory term ḣ + Uα + b(½ − a)α̇), which adds a pitching strip's
  camber-like circulation c q/2. The force point stays Q. With `added_mass` this is Theodorsen's 2-D
  theory, with R. T. Jones' C(k) in place of the exact one (|C_Jones(k) − C(k)| ≤ 0.0145 for every k,
  1.2–2.3 % of |C(k)| at k = 0.1–2; tests/test_added_mass.py).
* `unsteady_lifting_line`: the lifting line's downwash given dynamics of its own instead of being the
  steady far-wake relation at each instant (the paper's). The downwash comes from lagged Fourier
  coefficients ζ_n (m more lag states) of the circulation, w(θ) = Σ_n n ζ_n sin nθ / (2b sin θ), each
  following the strips' own coefficients G_n (of Γ = Σ G_n sin nθ) as
      ζ̇_n = λ_n (G_n − ζ_n),   λ_n = 4nŪ/b,   Ū the strips' mean speed,
  and Γ_i = ½a0c_i (U_i(φ0 α̂_i + x1_i + x2_i) − φ0 w_i) is explicit in the states (no solve). The time
  constant is the trailing wake's growth: after a step of mode n, trailers laid down at U from the
  lifting line induce at θ a downwash that builds up from zero to Prandtl's, with a deficit whose time
  integral is G_n sin nθ/(2πU) (Biot–Savart of semi-infinite trailers of length Ut), i.e. a first-order
  time constant b sin θ/(nπU) at θ, whose spanwise mean is b/(4nU). This is the quasi-steady-geometry,
  unsteady-vorticity trailing wake of the state-space unsteady lifting lines (Izraelevitz, Zhu &
  Triantafyllou, AIAA J. 55(4), 2017), reduced to one state per Fourier mode; the 2-D shed wake stays
  Wagner's. It has the steady lifting line as its steady state, and for a flapping wing (k = πfc/U near
  1.5, b/(4U) of 4 cycles at 10 Hz) it keeps most of the oscillating downwash out, which the steady one
  applies at once. (R. T. Jones' 1940 finite-aspect-ratio indicial functions were the alternative: they
  are for the lift of a whole elliptic wing, not for strips along an arbitrary planform.)

* `induced_drag`: the lift perpendicular to the strip's effective velocity instead of its own. The paper's
  lift ρΓΔy is perpendicular to the strip's own air-relative velocity (u_c, u_n), so a flapping strip's lift
  tilts forward by its whole kinematic angle: the thrust. But the circulation is set by the effective
  angle α_e (Wagner's lag, the lifting line's downwash), i.e. by the normal velocity −Uα_e that the strip
  meets once its wakes' induced velocities are added; Kutta–Joukowski at that velocity turns the lift back
  by a force −ρΔyΓ (Uα̂ − Uα_e) along e_c, Uα_e = Γ/(½a0c). At a steady state this is −ρΔyΓw, Prandtl's
  induced drag; for a 2-D plate in harmonic plunge it makes the mean thrust πρbω²h²|C(k)|² (Garrick's,
  whose leading-edge suction goes with the square of the lagged upwash), where the paper's lift gives
  πρbω²h² Re C(k): at k = 1.45 that is 1.9 times too much.

In the paper's form (eq. 1), ξ̇ = A_ξ(t) ξ + B_ξ(t) y1, y2 = C_ξ(t) ξ + D_ξ(t) y1 holds exactly with
y1 = α̂ (the strips' equivalent angles of attack) and y2 = the strips' lifts; the matrices depend on time
through the strip speeds U(t) (`IndicialAero.state_space`). Drag and the force directions are a static
map of the kinematics added to y2.

Robot layout: the strips come from the wing planform (planform.py, the group's rule [S]): strip k of a
wing rides on its segment's bone (humerus: 2 strips, radius: 6) at its distance d from the segment's
root along the bone (the shoulder P5 along the bone line P5→P6, the elbow P6 along the radius's planar
(1, 0)); its force point Q lies dc_x = x_front − c/4 forward of the bone line, i.e. at body x = wing
plane + dc_x (the reversed planform, the default: 58–62 mm ahead at the root, 88 mm behind at the tip);
chord along body x, span e_s along the bone (outward), normal e_n the in-plane perpendicular (up on a
level wing, on both wings). Frames as in plant.py: link frame L at the pivot, p_LQ = (x, s·a, b) for
link-planar (a, b). The strips' Glauert angles use the extended wing's span, 0.414 m.

scripts/flight_envelope.py compares the lift laws over forward speed and pitch for the nominal gait.

Air density: default 1.225 kg/m³ (sea level); the Aerobat group's models used 1.0.
"""

import copy
import dataclasses
import math
import typing
from types import SimpleNamespace
from typing import NamedTuple

import numpy as np
from pydrake.common.value import AbstractValue, Value
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialForce, SpatialVelocity
from pydrake.multibody.plant import ExternallyAppliedSpatialForce_, MultibodyPlant
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.framework import DiagramBuilder, LeafSystem, ValueProducer

from aerobat_drake.aero.kernels import (
    LIFT_LAW_CODES,
    lag_state_loads,
    rk4_step_and_lag_state_loads,
    rk4_step_and_loads,
    strip_airflow_and_lag_equations,
    strip_airflow_and_wagner_equations,
    strip_loads,
)
from aerobat_drake.config import ConfigError, check_choice, check_length, check_positive, check_range, validate
from aerobat_drake.robot.kinematics import ArmwingGeometry
from aerobat_drake.robot.model_file import SIDES
from aerobat_drake.robot.planform import WingPlanform

_DEG = math.pi / 180.0

HIGH_ALPHA_MODELS = ("normal_velocity", "linear", "limited", "flat_plate", "fitted")
"""Choices of `AeroConfig.high_alpha_model`; see the module docstring."""
LAG_INTEGRATIONS = ("plant_step", "continuous")
"""Choices of `AeroConfig.lag_integration`."""

_AppliedForce = ExternallyAppliedSpatialForce_[float]


@dataclasses.dataclass
class AeroConfig:
    """Σ_Aero: strip layout, Wagner and lifting-line settings, force laws and air density."""

    air_density: float = 1.225
    """ρ, kg/m³ (sea level; the Aerobat group used 1.0)."""
    lift_slope: float = 2.0 * math.pi
    """Section lift slope a0, 1/rad."""
    unsteady: bool = True
    """Wagner lag on (True) or quasi-steady (False: φ ≡ 1)."""
    wagner_amplitudes: list[float] = dataclasses.field(default_factory=lambda: [0.165, 0.335])
    """A1, A2 of φ(s) = 1 − A1 e^(−b1 s) − A2 e^(−b2 s) (R. T. Jones)."""
    wagner_rates: list[float] = dataclasses.field(default_factory=lambda: [0.0455, 0.3])
    """b1, b2 (per unit reduced time s = 2Ut/c)."""
    lifting_line: bool = True
    """Couple the strips by Prandtl's lifting line (False: independent 2-D strips)."""
    fourier_terms: typing.Optional[int] = None
    """Number of Fourier terms of Γ(θ) over the whole span, at most the number of strips; None: one per
    strip (16 on the robot), so that the lifting line is solved exactly at the strips (collocation)."""
    high_alpha_model: str = "normal_velocity"
    """One of HIGH_ALPHA_MODELS: "normal_velocity", "linear", "limited", "flat_plate", "fitted" (module
    docstring). Default "normal_velocity": the Aerobat group's law, the paper's model [S]; "flat_plate" is
    the bounded alternative (zero lift broadside). scripts/flight_envelope.py compares the choices."""
    cl_max: float = math.pi
    """Amplitude of "flat_plate" and largest lift coefficient of "limited". Default a0/2 = π: the attached-
    flow flat plate C_N = 2π sin α, C_L = C_N cos α = π sin 2α, slope 2π at small α; with the lifting line
    the extended robot wing (AR 3.6) then peaks at C_L ≈ 1.84 at 45°, the peak (1.8) of the group's
    revolving-wing fit [A]."""
    lift_fit: list[float] = dataclasses.field(default_factory=lambda: [0.225, 1.58, 2.13, -7.2])
    """(k0, k1, k2, k3_deg) of the fitted lift C_L = k0 + k1 sin(k2·α_deg + k3_deg), 0 ≤ α ≤ 90°."""
    drag_fit: list[float] = dataclasses.field(default_factory=lambda: [1.92, 1.55, 2.04, -9.82])
    """(d0, d1, d2, d3_deg) of the drag fit C_D = d0 − d1 cos(d2·α_deg + d3_deg); all zero: no drag."""
    added_mass: bool = False
    """Theodorsen's non-circulatory force and moment of each strip (module docstring), from its mid-chord
    normal acceleration and its pitch rate and acceleration, differenced over the plant's steps (needs
    `lag_integration` "plant_step", or an IndicialAero time step). Off: the paper's model."""
    three_quarter_chord: bool = False
    """Take each strip's air-relative velocity at its three-quarter chord (thin-airfoil theory's boundary
    condition for the circulation of a pitching strip) instead of at its quarter-chord force point Q. Off:
    the paper's model (at Q)."""
    unsteady_lifting_line: bool = False
    """Give the lifting line's downwash the trailing wake's lag (one state per Fourier term, module
    docstring) instead of the steady relation at each instant. Off: the paper's model (needs
    `lifting_line`)."""
    induced_drag: bool = False
    """Turn each strip's lift from its own velocity to its effective one, with the velocities its wakes
    induce (module docstring): Prandtl's induced drag and Garrick's leading-edge suction. Off: the paper's
    model (the lift perpendicular to the strip's own velocity)."""
    lag_integration: str = "plant_step"
    """How `add_indicial_aero` integrates the Wagner lag states ξ. "plant_step" (default): ξ is discrete
    state, advanced half a step after each step of the (discrete) plant by one classical fourth-order
    Runge–Kutta step (the paper's integrator at its 1e-4 s step) at the airflow of the plant's new state;
    the plant's state, and so the airflow, is constant over a step, so the lag equations are linear with
    constant coefficients there and the step costs four matrix–vector products, with no continuous
    integrator in the loop. "continuous": ξ is continuous state, integrated by the simulator's integrator
    (RK3 in the scenarios), also driven by the airflow after the plant's step. A standalone `IndicialAero`
    (no plant) is continuous unless it is given a time step."""
    update_period: typing.Optional[float] = None
    """With "plant_step": the period of Σ_Aero's steps, s, a whole number k of plant steps (a fidelity
    setting: the lag states take one RK4 step of this length at the airflow of the plant's state then, and
    the forces of the new lag states are held for the plant's next k steps). None: every plant step (the
    paper's 1e-4 s)."""

    def validate(self, path: str) -> None:
        check_positive(f"{path}.air_density", self.air_density)
        check_positive(f"{path}.lift_slope", self.lift_slope)
        check_length(f"{path}.wagner_amplitudes", self.wagner_amplitudes, 2)
        check_length(f"{path}.wagner_rates", self.wagner_rates, 2)
        for i, a in enumerate(self.wagner_amplitudes):
            check_range(f"{path}.wagner_amplitudes[{i}]", a, 0.0, 1.0)
        if sum(self.wagner_amplitudes) >= 1.0:
            raise ConfigError(f"{path}.wagner_amplitudes = {self.wagner_amplitudes!r} is invalid: "
                              "A1 + A2 must be < 1 (φ(0) = 1 − A1 − A2 > 0)")
        for i, b in enumerate(self.wagner_rates):
            check_positive(f"{path}.wagner_rates[{i}]", b)
        if self.fourier_terms is not None and self.fourier_terms < 1:
            raise ConfigError(f"{path}.fourier_terms = {self.fourier_terms!r} is invalid: must be >= 1")
        check_choice(f"{path}.high_alpha_model", self.high_alpha_model, HIGH_ALPHA_MODELS)
        check_positive(f"{path}.cl_max", self.cl_max)
        check_length(f"{path}.lift_fit", self.lift_fit, 4)
        check_length(f"{path}.drag_fit", self.drag_fit, 4)
        check_choice(f"{path}.lag_integration", self.lag_integration, LAG_INTEGRATIONS)
        if self.update_period is not None:
            check_positive(f"{path}.update_period", self.update_period)
        if self.unsteady_lifting_line and not self.lifting_line:
            raise ConfigError(f"{path}.unsteady_lifting_line = True is invalid: it needs {path}.lifting_line")
        if not self.drag_fit[0] >= abs(self.drag_fit[1]):
            raise ConfigError(f"{path}.drag_fit = {self.drag_fit!r} is invalid: needs d0 >= |d1| so that "
                              "C_D >= 0 at every angle")


@dataclasses.dataclass(frozen=True)
class StripGeometry:
    """Strips resolved to the bodies that carry them (arrays over N strips; K distinct bodies).

    Geometry in each strip's body frame L: p_LQ the quarter-chord point, e_c, e_s, e_n unit vectors
    (chordwise to the leading edge, spanwise, normal). Glauert angles θ = arccos(2y/b) in (0, π).
    """

    names: tuple[str, ...]
    body_indices: tuple[int, ...]
    """The K body indices (of the plant's / the motion source's body lists) that carry strips."""
    slot: np.ndarray
    """(N,) index into body_indices of each strip's body."""
    p_LQ: np.ndarray
    """(N, 3) quarter-chord points in their bodies, m."""
    e_c_L: np.ndarray
    e_s_L: np.ndarray
    e_n_L: np.ndarray
    chord: np.ndarray
    width: np.ndarray
    glauert_angle: np.ndarray
    span: float

    @property
    def count(self) -> int:
        return len(self.names)

    def __post_init__(self):
        n = len(self.names)
        for name in ("slot", "chord", "width", "glauert_angle"):
            if getattr(self, name).shape != (n,):
                raise ValueError(f"StripGeometry.{name} must have shape ({n},), got {getattr(self, name).shape}")
        for name in ("p_LQ", "e_c_L", "e_s_L", "e_n_L"):
            if getattr(self, name).shape != (n, 3):
                raise ValueError(f"StripGeometry.{name} must have shape ({n}, 3), got {getattr(self, name).shape}")
        if not (np.all(self.glauert_angle > 0) and np.all(self.glauert_angle < math.pi)):
            raise ValueError("StripGeometry.glauert_angle must lie in (0, π): every strip inside the span")
        if np.any(self.slot < 0) or np.any(self.slot >= len(self.body_indices)):
            raise ValueError("StripGeometry.slot must index body_indices")


def robot_strip_geometry(planform: WingPlanform, body_index: dict[str, int],
                         geometry: ArmwingGeometry = ArmwingGeometry()) -> StripGeometry:
    """The robot's strips on the bodies f"{side}_humerus" and f"{side}_radius" (left wing first).

    Args:
        planform: the left wing's planform (the right wing is its mirror); its strips by the group's rule.
        body_index: body name → index in the body_poses list (e.g. the plant's BodyIndex values).
        geometry: the armwing geometry (the humerus bone line P5→P6 is `geometry.elbow_offset`).
    """
    strips = planform.strips()
    bone_line = np.asarray(geometry.elbow_offset) / np.linalg.norm(geometry.elbow_offset)  # planar (a, b) in H
    names, slots, p, ec, es, en, chord, width, theta = [], [], [], [], [], [], [], [], []
    bodies = []
    for side, s in SIDES:
        for bone in ("humerus", "radius"):
            bodies.append(body_index[f"{side}_{bone}"])
        for k, (y, d, c, x_q, dy, bone) in enumerate(zip(*strips[1:], strips.bone)):
            if bone == "humerus":
                a_hat, slot = bone_line, len(bodies) - 2
            else:
                a_hat, slot = np.array([1.0, 0.0]), len(bodies) - 1
            names.append(f"{side}_strip_{k + 1}")
            slots.append(slot)
            p.append([x_q, s * d * a_hat[0], d * a_hat[1]])
            ec.append([1.0, 0.0, 0.0])
            es.append([0.0, s * a_hat[0], a_hat[1]])
            en.append([0.0, -s * a_hat[1], a_hat[0]])
            chord.append(c)
            width.append(dy)
            glauert = math.acos(2.0 * y / planform.span)
            theta.append(glauert if s > 0 else math.pi - glauert)
    return StripGeometry(tuple(names), tuple(bodies), np.array(slots), np.array(p), np.array(ec), np.array(es),
                         np.array(en), np.array(chord), np.array(width), np.array(theta), planform.span)


def plain_wing_strip_geometry(chords, spanwise_positions, widths, span: float | None = None,
                              quarter_chord_x=0.0, body_index: int = 0) -> StripGeometry:
    """Strips of a flat wing rigid with one body A: chord along A's x (leading edge +x), span along A's y,
    normal A's z; strip i's quarter-chord point at (quarter_chord_x, y_i, 0) in A.

    Args:
        chords: per strip, m.
        spanwise_positions: per strip, y from the wing's centre line (either sign), m.
        widths: per strip, m.
        span: tip-to-tip span for the lifting line, m; default 2·max(|y| + width/2).
        quarter_chord_x: chordwise offset(s) of the quarter-chord points in A, m.
        body_index: index of A in the body_poses list.
    """
    c = np.atleast_1d(np.asarray(chords, dtype=float))
    y = np.atleast_1d(np.asarray(spanwise_positions, dtype=float))
    dy = np.atleast_1d(np.asarray(widths, dtype=float))
    if not (c.shape == y.shape == dy.shape) or c.ndim != 1:
        raise ValueError("chords, spanwise_positions and widths must be 1-D and of the same length")
    if np.any(c <= 0) or np.any(dy <= 0):
        raise ValueError("chords and widths must be > 0")
    b = float(span) if span is not None else 2.0 * float(np.max(np.abs(y) + 0.5 * dy))
    if np.any(np.abs(y) >= 0.5 * b):
        raise ValueError(f"every strip centre must lie inside the span |y| < b/2 = {0.5 * b} m")
    n = len(c)
    p = np.zeros((n, 3))
    p[:, 0] = quarter_chord_x
    p[:, 1] = y
    return StripGeometry(tuple(f"strip_{i + 1}" for i in range(n)), (int(body_index),), np.zeros(n, dtype=int), p,
                         np.tile([1.0, 0.0, 0.0], (n, 1)), np.tile([0.0, 1.0, 0.0], (n, 1)),
                         np.tile([0.0, 0.0, 1.0], (n, 1)), c, dy, np.arccos(2.0 * y / b), b)


@dataclasses.dataclass(frozen=True)
class MassModel:
    """Mass distribution for the total moment about the centre of mass: the bodies' masses and CoMs.

    The total force and moment are expressed in the frame of `base_body_index` (the robot's body B).
    """

    base_body_index: int
    body_indices: tuple[int, ...]
    masses: np.ndarray
    """(M,) kg."""
    p_BoBcm_B: np.ndarray
    """(M, 3) each body's centre of mass in its own frame, m."""

    @staticmethod
    def from_plant(plant: MultibodyPlant, base_body_name: str = "body") -> "MassModel":
        """All of the plant's bodies with mass (default masses and CoMs); base: the named body."""
        indices, masses, coms = [], [], []
        for i in range(1, plant.num_bodies()):
            body = plant.get_body(BodyIndex(i))
            mass = body.default_mass()
            if math.isfinite(mass) and mass > 0:
                indices.append(i)
                masses.append(mass)
                coms.append(np.asarray(body.default_com()).ravel())
        return MassModel(int(plant.GetBodyByName(base_body_name).index()), tuple(indices), np.array(masses),
                         np.array(coms).reshape(-1, 3))


class AeroStateSpace(NamedTuple):
    """The paper's Σ_Aero at one context: ξ̇ = A ξ + B y1, y2 = C ξ + D y1."""

    A: np.ndarray
    """(2N, 2N)."""
    B: np.ndarray
    """(2N, N)."""
    C: np.ndarray
    """(N, 2N)."""
    D: np.ndarray
    """(N, N)."""
    y1: np.ndarray
    """(N,) equivalent angles of attack α̂ = c_qs(α)/a0, rad."""
    speed: np.ndarray
    """(N,) strip speeds U that schedule the matrices, m/s."""


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (n, 3) arrays (cheaper than np.cross for small n)."""
    return np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
                     a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], axis=1)


class IndicialAero(LeafSystem):
    """Σ_Aero (module docstring): strips with two Wagner lag states each (ξ, 2N) and an algebraic lifting
    line; forces returned as one ExternallyAppliedSpatialForce per strip-carrying body. With the unsteady
    lifting line ξ has m wake states more (2N + m); with added mass (a time step only) the state holds the
    added mass's memory after ξ (4N: the last step's mid-chord normal velocities and pitch rates, and the
    accelerations of the forces held).

    ξ is continuous state (`time_step` None), or discrete state advanced by one classical RK4 step every
    `time_step` seconds at `step_offset` (default half a `time_step`: half a step after the plant's steps,
    when it steps with the plant; with a plant stepping k times as often, half a plant step), at the
    airflow of the plant's new state, the
    forces of the stepped ξ then held as state for the plant's next step (`AeroConfig.lag_integration`);
    `lag_state`, `set_lag_state` and `lag_derivatives` work in either case.

    Input ports:
        body_poses: list of RigidTransform X_WL indexed by body index (MultibodyPlant's port).
        body_spatial_velocities: list of SpatialVelocity V_WL (in W) indexed likewise.
        wind_velocity_W: (3,) air velocity in W, m/s; optional (unconnected: still air).
    With a `plant` (what `add_indicial_aero` builds), the two lists are replaced by
        plant_state: the plant's [q; v] (its state output port),
    and Σ_Aero evaluates the poses and velocities of the strips' bodies alone, in a scratch context of
    that plant (C++ kinematics), instead of reading every body's pose and velocity into Python.
    Output ports:
        spatial_forces: list of ExternallyAppliedSpatialForce (for get_applied_spatial_force_input_port).
        strip_lift (N, N; along e_L), strip_drag (N, N), strip_circulation (N, m²/s),
        strip_angle_of_attack (N, rad, α in (−π, π]),
        total_force_B (3, N) and total_moment_B (3, N·m, about the centre of mass of `mass_model`),
            both expressed in the base body's frame,
        strip_bound_vortex_W (6N, m): per strip the points Q − ½Δy·e_s and Q + ½Δy·e_s in W. Γ > 0
            circulates about e_c × e_n (right-hand rule), which is −s·e_s: from the second point to
            the first on the left wing, first to second on the right (`bound_vortex_sense`).

    Caching: "strip airflow" (u_c, u_n, U, α, α̂, the drag factor; from the inputs) is all the lag equations need:
    given the airflow, ξ̇ = M ξ + c is linear in ξ, and the airflow entry holds M and c, so a derivative
    is one matrix–vector product and a lag step four (in a diagram the inputs change only at the plant's
    steps). "strip loads" (Γ, downwash, lifts and the body wrenches; airflow and ξ) and "total force and
    moment" are computed once per context and shared by every output; with a time step, the step event
    computes the loads of its new ξ itself (the spatial forces it holds), and the logged outputs at the
    next publish find the airflow of the same plant state cached.
    """

    def __init__(self, strips: StripGeometry, config: AeroConfig | None = None,
                 mass_model: MassModel | None = None, name: str = "indicial_aero", time_step: float | None = None,
                 plant: MultibodyPlant | None = None, step_offset: float | None = None):
        super().__init__()
        self.config = config if config is not None else AeroConfig()
        validate(self.config, "aero")
        n = strips.count
        if self.config.lifting_line and (self.config.fourier_terms or n) > n:
            raise ConfigError(f"aero.fourier_terms = {self.config.fourier_terms} is invalid: must be at most "
                              f"the number of strips, {n}")
        self.strips = strips
        self.mass_model = mass_model if mass_model is not None else MassModel(
            strips.body_indices[0], (strips.body_indices[0],), np.ones(1), np.zeros((1, 3)))
        self.set_name(name)
        m = self.mass_model
        # p_Wcm = Σ_k X_WLk [m_k p_LkLcm; m_k] / Σ m: the stacked [R | p] of the bodies times this vector
        self._com_weights = (np.hstack([m.p_BoBcm_B, np.ones((len(m.masses), 1))]) * m.masses[:, None]).ravel() / np.sum(m.masses)
        cfg = self.config
        self._n, self._k = n, len(strips.body_indices)
        self._rho, self._a0 = cfg.air_density, cfg.lift_slope
        amplitudes = np.array(cfg.wagner_amplitudes) if cfg.unsteady else np.zeros(2)
        self._amp = amplitudes[:, None]
        self._phi0 = 1.0 - float(np.sum(amplitudes))
        self._rate = 2.0 * np.array(cfg.wagner_rates)[:, None] / strips.chord[None, :]
        self._wagner_gain = self._rate * self._amp  # (2, N): 2 b_k A_k / c, row k of ξ = [x1; x2]
        half_span_L = 0.5 * strips.width[:, None] * strips.e_s_L
        self._vortex_ends_L = np.concatenate([np.stack([strips.p_LQ - half_span_L, strips.p_LQ + half_span_L], axis=2),
                                              np.ones((n, 1, 2))], axis=1)  # (N, 4, 2): the ends Q ∓ ½Δy·e_s, homogeneous
        self._force_axes_L = np.stack([strips.e_c_L, strips.e_n_L], axis=2)  # (N, 3, 2): [e_c e_n]
        self._lift_factor = self._rho * strips.width
        drag_factor = 0.5 * self._rho * strips.chord * strips.width
        # Per strip ½ρcΔy·d0, ½ρcΔy·d1, d2, d3 (rad) of C_D = d0 − d1 cos(d2|α_w| + d3)
        self._drag_parameters = np.column_stack([drag_factor * cfg.drag_fit[0], drag_factor * cfg.drag_fit[1],
                                                 np.full(n, cfg.drag_fit[2]), np.full(n, cfg.drag_fit[3] * _DEG)])
        self._gamma_matrix, self._downwash_matrix = self._lifting_line_matrices()
        self._wake = self._wake_matrices()
        self._wake_modes = self._wake.rate.shape[0]
        self._lift_law = LIFT_LAW_CODES[cfg.high_alpha_model]
        self._lift_law_parameters = np.array([cfg.cl_max, *cfg.lift_fit[:3], cfg.lift_fit[3] * _DEG])
        self._slot = np.ascontiguousarray(strips.slot, dtype=np.int64)
        self._strip_frames = tuple(np.ascontiguousarray(a, dtype=float) for a in (strips.p_LQ, strips.e_c_L, strips.e_n_L))
        chord_L = strips.chord[:, None] * strips.e_c_L
        # The point whose air-relative velocity drives the strip: Q, or the three-quarter chord half a chord behind.
        self._airflow_points = (np.ascontiguousarray(strips.p_LQ - 0.5 * chord_L) if cfg.three_quarter_chord
                                else self._strip_frames[0])
        if cfg.added_mass and time_step is None:
            raise ConfigError(f"aero.added_mass = True is invalid for {name} without a time step: the accelerations "
                              "are differenced over the plant's steps (aero.lag_integration: plant_step)")
        # The kernels of the options, else the paper's (three_quarter_chord only moves the airflow's point), and
        # their constant arrays in the kernels' order (aero_kernels: empty arrays turn an option off).
        self._options = cfg.added_mass or cfg.unsteady_lifting_line or cfg.induced_drag
        self._memory_size = 4 * n if cfg.added_mass else 0  # the added mass's memory, after ξ in the state
        if self._options:
            wake, none = self._wake, np.zeros(0)
            pitch_axes = np.ascontiguousarray(np.cross(strips.e_c_L, strips.e_n_L))
            self._force_axes_L = np.concatenate([self._force_axes_L, pitch_axes[:, :, None]], axis=2)  # [e_c e_n e_a]
            p_LQ, e_c, e_n = self._strip_frames
            # The mid-chord's place along e_c from the airflow's point (added mass): −c/4 from Q, +c/4 from ¾c.
            mid_offset = (0.25 if cfg.three_quarter_chord else -0.25) * strips.chord if cfg.added_mass else none
            self._option_airflow_arrays = (
                self._slot, self._airflow_points, e_c, e_n, self._lift_law, self._a0, self._lift_law_parameters,
                self._drag_parameters, self._phi0, self._downwash_matrix, self._wagner_gain, self._rate, wake.downwash,
                wake.fit, wake.fit_downwash, wake.rate, pitch_axes, mid_offset)
            self._option_load_arrays = (
                self._gamma_matrix, self._downwash_matrix, wake.gamma, wake.downwash, self._phi0, self._lift_factor,
                self._slot, p_LQ, e_c, e_n,
                0.5 * self._a0 * strips.chord if cfg.induced_drag else none,  # ½a0c, m
                self._rho * math.pi * 0.25 * strips.chord**2 * strips.width if cfg.added_mass else none,  # m, kg
                np.ascontiguousarray(strips.chord), pitch_axes)
        self._still_air = np.zeros(3)
        self._applied_forces = []  # output buffers: body and point set once, F_Bq_W written at each calc
        for b in strips.body_indices:
            force = _AppliedForce()
            force.body_index, force.p_BoBq_B = BodyIndex(b), np.zeros(3)
            self._applied_forces.append(force)

        self._plant = plant
        if plant is None:
            self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
            self._velocities = self.DeclareAbstractInputPort("body_spatial_velocities",
                                                             AbstractValue.Make([SpatialVelocity()]))
            kinematics_inputs = (self._poses, self._velocities)
        else:
            # A scratch context: overwritten with the input state before every use, so it holds nothing
            # between calls and serves every context of this system.
            self._scratch = plant.CreateDefaultContext()
            self._scratch_state = None  # the [q; v] array last put into the scratch context
            self._strip_bodies = [plant.get_body(BodyIndex(b)) for b in strips.body_indices]
            self._plant_state = self.DeclareVectorInputPort("plant_state", plant.num_multibody_states())
            kinematics_inputs = (self._plant_state,)
        self._wind = self.DeclareVectorInputPort("wind_velocity_W", 3)
        self.time_step = time_step
        """The period of the discrete lag states' RK4 steps, s; None: ξ is continuous state."""
        if time_step is None:
            self.DeclareContinuousState(self.num_lag_states())
            lag_ticket = self.xc_ticket()
        else:
            check_positive("IndicialAero time_step", time_step)
            # ξ, and with added mass its memory after it: the strips' mid-chord normal velocities and pitch rates at
            # the last step, then the accelerations of the forces held (their backward differences).
            self.DeclareDiscreteState(self.num_lag_states() + self._memory_size)
            # The forces the plant applies over its next step, held as state (the output serves them from C++).
            self._forces_state = self.DeclareAbstractState(AbstractValue.Make(self._applied_forces))
            self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize_forces)
            self.DeclarePeriodicUnrestrictedUpdateEvent(
                time_step, 0.5 * time_step if step_offset is None else step_offset, self._step_lag_states)
            lag_ticket = self.xd_ticket()

        def cache(description, calc, prerequisites):
            return self.DeclareCacheEntry(description, ValueProducer(
                allocate=Value[object](SimpleNamespace()).Clone, calc=calc), prerequisites)

        self._airflow = cache("strip airflow", self._calc_airflow,
                              {self.input_port_ticket(p.get_index()) for p in kinematics_inputs + (self._wind,)})
        self._loads = cache("strip loads", self._calc_loads, {self._airflow.ticket(), lag_ticket})
        self._totals = cache("total force and moment", self._calc_totals, {self._loads.ticket()})
        airflow, loads = {self._airflow.ticket()}, {self._loads.ticket()}

        def vector_output(name, size, cache_entry, field, prerequisites):
            return self.DeclareVectorOutputPort(
                name, size, lambda c, o: o.SetFromVector(getattr(cache_entry.Eval(c), field)), prerequisites)

        if time_step is None:
            self._spatial_forces = self.DeclareAbstractOutputPort(
                "spatial_forces", lambda: AbstractValue.Make([_AppliedForce()]),
                lambda context, output: output.set_value(self._forces(self._loads.Eval(context).wrench_W)),
                prerequisites_of_calc=loads)
        else:
            self._spatial_forces = self.DeclareStateOutputPort("spatial_forces", self._forces_state)
        self._strip_outputs = {
            "strip_lift": vector_output("strip_lift", n, self._loads, "lift", loads),
            "strip_drag": self.DeclareVectorOutputPort("strip_drag", n, self._calc_strip_drag, airflow),
            "strip_circulation": vector_output("strip_circulation", n, self._loads, "gamma", loads),
            "strip_angle_of_attack": vector_output("strip_angle_of_attack", n, self._airflow, "alpha", airflow),
        }
        totals = {self._totals.ticket()}
        self._total_force = vector_output("total_force_B", 3, self._totals, "force_B", totals)
        self._total_moment = vector_output("total_moment_B", 3, self._totals, "moment_B", totals)
        self._bound_vortex = self.DeclareVectorOutputPort(
            "strip_bound_vortex_W", 6 * n, self._calc_bound_vortex, airflow)
        self._strip_force = self.DeclareVectorOutputPort(
            "strip_force_W", 3 * n, self._calc_strip_force, loads)

    # ----- ports
    def get_body_poses_input_port(self):
        """(Without a plant.)"""
        return self._poses

    def get_body_spatial_velocities_input_port(self):
        """(Without a plant.)"""
        return self._velocities

    def get_plant_state_input_port(self):
        """(With a plant.)"""
        return self._plant_state

    def get_wind_velocity_input_port(self):
        return self._wind

    def get_spatial_forces_output_port(self):
        return self._spatial_forces

    def get_strip_output_port(self, name: str):
        """One of "strip_lift", "strip_drag", "strip_circulation", "strip_angle_of_attack"."""
        return self._strip_outputs[name]

    def get_total_force_output_port(self):
        return self._total_force

    def get_total_moment_output_port(self):
        return self._total_moment

    def get_bound_vortex_output_port(self):
        return self._bound_vortex

    def get_strip_force_output_port(self):
        """Each strip's aerodynamic force (lift + drag, and the options' forces) in W, N, at its quarter-chord
        point (3·N)."""
        return self._strip_force

    @property
    def bound_vortex_sense(self) -> np.ndarray:
        """(N,) +1 where Γ > 0 circulates about the segment's first→second point, −1 where the reverse."""
        e_s = self.strips.e_s_L
        axis = np.cross(self.strips.e_c_L, self.strips.e_n_L)
        return np.sign(np.sum(axis * e_s, axis=1))

    # ----- model
    def _lifting_line_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """Constant maps r ↦ Γ and r ↦ w, r_i = U_i (φ0 α̂_i + x1_i + x2_i) (module docstring)."""
        strips, n = self.strips, self._n
        if not self.config.lifting_line or self.config.unsteady_lifting_line:  # (the latter's w is a state)
            return np.diag(0.5 * self._a0 * strips.chord), np.zeros((n, n))
        theta = strips.glauert_angle[:, None]
        order = np.arange(1, (self.config.fourier_terms or n) + 1)[None, :]
        sines = np.sin(order * theta)  # Γ_i = Σ G_n sin nθ_i
        downwash = order * sines / (2.0 * strips.span * np.sin(theta))  # w_i = Σ n G_n sin nθ_i / (2b sin θ_i)
        system = 2.0 * sines / (self._a0 * strips.chord[:, None]) + self._phi0 * downwash
        solve = np.linalg.pinv(system)
        return sines @ solve, downwash @ solve

    def _wake_matrices(self) -> SimpleNamespace:
        """The unsteady lifting line's constant matrices (module docstring; m = 0 columns or rows without it):
        gamma (N, m) Γ_ζ = −φ0 diag(½a0c) W and downwash (N, m) W, the wake states' parts of Γ and w; fit (m, N)
        P = S⁺ diag(½a0c) with S_in = sin nθ_i; fit_downwash (m, m) φ0 P W; rate (m,) 4n/b, 1/m."""
        strips, n = self.strips, self._n
        m = (self.config.fourier_terms or n) if self.config.unsteady_lifting_line else 0
        theta = strips.glauert_angle[:, None]
        order = np.arange(1, m + 1)[None, :]
        sines = np.sin(order * theta)
        downwash = order * sines / (2.0 * strips.span * np.sin(theta))
        half_slope_chord = 0.5 * self._a0 * strips.chord
        fit = np.linalg.pinv(sines) * half_slope_chord[None, :] if m else np.zeros((0, n))
        return SimpleNamespace(gamma=np.ascontiguousarray(-self._phi0 * half_slope_chord[:, None] * downwash),
                               downwash=np.ascontiguousarray(downwash), fit=np.ascontiguousarray(fit),
                               fit_downwash=np.ascontiguousarray(self._phi0 * fit @ downwash),
                               rate=4.0 * order[0].astype(float) / strips.span)

    def _strip_body_kinematics(self, context, out) -> tuple[np.ndarray, np.ndarray]:
        """X (K, 3, 4) [R_WL | p_WL] and V (K, 6) [ω_WL; v_WLo] in W of the strips' bodies; keeps in `out`
        what `_centre_of_mass_and_base_rotation` needs later."""
        if self._plant is not None:
            plant, scratch = self._plant, self._scratch
            out.plant_state = state = self._plant_state.Eval(context)
            plant.SetPositionsAndVelocities(scratch, state)
            self._scratch_state = state
            return (np.array([plant.EvalBodyPoseInWorld(scratch, b).GetAsMatrix34() for b in self._strip_bodies]),
                    np.array([plant.EvalBodySpatialVelocityInWorld(scratch, b).get_coeffs()
                              for b in self._strip_bodies]))
        out.poses = poses = self._poses.Eval(context)
        velocities = self._velocities.Eval(context)
        try:
            return (np.array([poses[i].GetAsMatrix34() for i in self.strips.body_indices]),
                    np.array([velocities[i].get_coeffs() for i in self.strips.body_indices]))
        except IndexError:
            raise RuntimeError(f"{self.get_name()}: the body_poses / body_spatial_velocities lists have "
                               f"{len(poses)} / {len(velocities)} entries; the strips need bodies "
                               f"{self.strips.body_indices}") from None

    def _centre_of_mass_and_base_rotation(self, air) -> tuple[np.ndarray, np.ndarray]:
        """p_Wcm (3,) of the mass model and R_WB (3, 3) of its base body at the airflow `air`'s inputs.
        (With a plant, `add_indicial_aero`'s mass model is the plant's own: all its bodies.)"""
        m = self.mass_model
        if self._plant is None:
            poses = air.poses
            return (np.hstack([poses[i].GetAsMatrix34() for i in m.body_indices]) @ self._com_weights,
                    poses[m.base_body_index].rotation().matrix())
        plant, scratch = self._plant, self._scratch
        if air.plant_state is not self._scratch_state:  # (else the scratch's kinematics are those of `air`)
            plant.SetPositionsAndVelocities(scratch, air.plant_state)
            self._scratch_state = air.plant_state
        return (plant.CalcCenterOfMassPositionInWorld(scratch),
                plant.EvalBodyPoseInWorld(scratch, plant.get_body(BodyIndex(m.base_body_index))).rotation().matrix())

    def _calc_airflow(self, context, value) -> None:
        out = value.get_mutable_value()
        X, V = self._strip_body_kinematics(context, out)
        wind = self._wind.Eval(context) if self._wind.HasValue(context) else self._still_air
        _, e_c, e_n = self._strip_frames
        if self._options:
            (out.u_c, out.u_n, out.speed, out.alpha, out.alpha_hat, out.drag_factor, finite, out.wagner_matrix,
             out.wagner_offset, out.normal_velocity, out.rotation_rates) = strip_airflow_and_lag_equations(
                X, V, wind, *self._option_airflow_arrays)
        else:
            (out.u_c, out.u_n, out.speed, out.alpha, out.alpha_hat, out.drag_factor, finite,
             out.wagner_matrix, out.wagner_offset) = strip_airflow_and_wagner_equations(
                X, V, wind, self._slot, self._airflow_points, e_c, e_n, self._lift_law, self._a0,
                self._lift_law_parameters, self._drag_parameters, self._phi0, self._downwash_matrix, self._wagner_gain,
                self._rate)
        if not finite:
            self._raise_non_finite(context, X, V, wind)
        out.X = X

    def _raise_non_finite(self, context, X, V, wind) -> None:
        """Names the first strip whose body pose or velocity is not finite, or the wind."""
        if not np.all(np.isfinite(wind)):
            raise RuntimeError(f"{self.get_name()}: the wind {wind} is not finite at t = {context.get_time()} s")
        bad_body = ~(np.isfinite(X).all(axis=(1, 2)) & np.isfinite(V).all(axis=1))
        name = self.strips.names[int(np.flatnonzero(bad_body[self.strips.slot])[0])]
        raise RuntimeError(f"{self.get_name()}: strip {name} has a non-finite body pose or body velocity "
                           f"at t = {context.get_time()} s")

    def _calc_loads(self, context, value) -> None:
        """Γ and the downwash w (lifting line), the strip lifts ρUΓΔy, the strip forces
        f = a_c e_c + a_n e_n and their sum into one wrench per body about its origin, in W
        (aero_kernels.strip_loads)."""
        out = value.get_mutable_value()
        air = self._airflow.Eval(context)
        xi = self._lag_state_view(context)
        if self._options:  # (with a force component along the pitch axis e_a, the added mass's)
            (out.gamma, out.downwash, out.lift, out.chordwise, out.normal, out.spanwise, out.wrench_W,
             finite) = self._lag_state_loads(air, self._state_view(context))
        else:
            p_LQ, e_c, e_n = self._strip_frames
            out.gamma, out.downwash, out.lift, out.chordwise, out.normal, out.wrench_W, finite = strip_loads(
                self._gamma_matrix, self._downwash_matrix, self._phi0, air.alpha_hat, xi, air.speed, air.u_c, air.u_n,
                air.drag_factor, self._lift_factor, air.X, self._slot, p_LQ, e_c, e_n)
        if not finite:
            self._raise_non_finite_lag_state(context, np.asarray(xi))

    def _lag_state_loads(self, air, state):
        """aero_kernels.lag_state_loads (the options' loads) at the airflow `air` and the state [ξ; memory]."""
        return lag_state_loads(state, air.alpha_hat, air.speed, air.u_c, air.u_n, air.drag_factor, air.X,
                               air.rotation_rates, *self._option_load_arrays)

    def _state_view(self, context) -> np.ndarray:
        """ξ and, with added mass, its memory after it: the whole state vector (the discrete state's read-only
        view, or a copy of the continuous state)."""
        if self.time_step is None:
            return context.get_continuous_state_vector().CopyToVector()
        return context.get_discrete_state(0).value()

    def _raise_non_finite_lag_state(self, context, xi) -> None:
        bad = int(np.flatnonzero(~np.isfinite(xi))[0])
        if bad < 2 * self._n:
            x = np.reshape(xi[:2 * self._n], (2, self._n))
            strip = bad % self._n
            raise RuntimeError(f"{self.get_name()}: the Wagner lag state of strip {self.strips.names[strip]} is "
                               f"not finite ({x[:, strip]}) at t = {context.get_time()} s")
        raise RuntimeError(f"{self.get_name()}: the wake lag state of Fourier term {bad - 2 * self._n + 1} is not "
                           f"finite ({xi[bad]}) at t = {context.get_time()} s")

    def DoCalcTimeDerivatives(self, context, derivatives) -> None:
        if self.time_step is None:  # (the simulator asks every system, continuous state or not)
            derivatives.SetFromVector(self.lag_derivatives(context))

    def _initialize_forces(self, context, state) -> None:
        """The forces of the initial state, for the plant's first step (with added mass, the memory starts at
        the initial velocities and no acceleration)."""
        if self.config.added_mass:
            air, n = self._airflow.Eval(context), self._n
            start = np.concatenate([self._lag_state_view(context), air.normal_velocity, air.rotation_rates[0],
                                    np.zeros(2 * n)])
            state.get_mutable_discrete_state().set_value(0, start)
            wrench_W = self._lag_state_loads(air, start)[6]
        else:
            wrench_W = self._loads.Eval(context).wrench_W
        state.get_mutable_abstract_state(self._forces_state).set_value(self._forces(wrench_W))

    def _step_lag_states(self, context, state) -> None:
        """Half a step after each of the plant's steps (so at the airflow of the plant's new state): ξ ← ξ + h
        (I + hM/2 + (hM)²/6 + (hM)³/24)(Mξ + c), classical RK4 over one step of ξ̇ = Mξ + c, exact to round-off
        for M and c constant over the step; then the forces at the new ξ, which the plant applies over its
        next step. (The same coupling as continuous lag states integrated after each plant step.)"""
        air = self._airflow.Eval(context)
        if self._options:
            xi, wrench_W, finite = rk4_step_and_lag_state_loads(
                air.wagner_matrix, air.wagner_offset, context.get_discrete_state(0).value(), self.time_step,
                air.alpha_hat, air.speed, air.u_c, air.u_n, air.drag_factor, air.X, air.normal_velocity,
                air.rotation_rates, *self._option_load_arrays)  # (xi: ξ and the memory)
        else:
            p_LQ, e_c, e_n = self._strip_frames
            xi, *_, wrench_W, finite = rk4_step_and_loads(
                air.wagner_matrix, air.wagner_offset, self._lag_state_view(context), self.time_step,
                self._gamma_matrix, self._downwash_matrix, self._phi0, air.alpha_hat, air.speed, air.u_c, air.u_n,
                air.drag_factor, self._lift_factor, air.X, self._slot, p_LQ, e_c, e_n)
        if not finite:
            self._raise_non_finite_lag_state(context, xi[:self.num_lag_states()])
        state.get_mutable_discrete_state().set_value(0, xi)
        state.get_mutable_abstract_state(self._forces_state).set_value(self._forces(wrench_W))

    def num_lag_states(self) -> int:
        """2N: x1 and x2 of each strip; with the unsteady lifting line, 2N + m: the m wake states ζ after them."""
        return 2 * self._n + self._wake_modes

    def lag_state(self, context) -> np.ndarray:
        """ξ = [x1; x2] (2N,) (or [x1; x2; ζ]), a copy; continuous or discrete state (`time_step`)."""
        return np.array(self._lag_state_view(context))

    def _lag_state_view(self, context) -> np.ndarray:
        """ξ without a copy where it can (the discrete state's read-only view)."""
        state = self._state_view(context)
        return state[:self.num_lag_states()] if self._memory_size else state

    def set_lag_state(self, context, xi) -> None:
        """Sets ξ (`num_lag_states()`) in this system's `context`."""
        xi = np.asarray(xi, dtype=float)
        if xi.shape != (self.num_lag_states(),):
            raise ValueError(f"{self.get_name()}: the lag state needs {self.num_lag_states()} entries, got shape "
                             f"{xi.shape}")
        if self.time_step is None:
            context.SetContinuousState(xi)
        else:  # (with added mass, its memory after ξ stays)
            context.SetDiscreteState(0, np.concatenate([xi, self._state_view(context)[xi.size:]]))

    def lag_derivatives(self, context) -> np.ndarray:
        """ξ̇ = M ξ + c at `context` (2N,), 1/s."""
        air = self._airflow.Eval(context)
        return air.wagner_matrix @ self.lag_state(context) + air.wagner_offset

    def spatial_forces_at(self, context) -> list:
        """The ExternallyAppliedSpatialForce list at `context`'s inputs and lag state (new objects). With a
        time step the `spatial_forces` output holds these from the step after the state was set (it is state:
        the forces the plant applies over its step); without, the output is this."""
        return [copy.copy(force) for force in self._forces(self._loads.Eval(context).wrench_W)]

    def _forces(self, wrench_W: np.ndarray) -> list:
        """The ExternallyAppliedSpatialForce list of the body wrenches (K, 2, 3) (the buffers, rewritten)."""
        for force, wrench in zip(self._applied_forces, wrench_W.reshape(self._k, 6)):
            force.F_Bq_W = SpatialForce(wrench)
        return self._applied_forces

    def _calc_totals(self, context, value) -> None:
        """Total force and moment about the mass model's CoM, both in the base body's frame."""
        out = value.get_mutable_value()
        air = self._airflow.Eval(context)
        wrench_W, X_bodies = self._loads.Eval(context).wrench_W, air.X
        p_Wcm, R_WB = self._centre_of_mass_and_base_rotation(air)
        torque_W, force_W = wrench_W[:, 0], wrench_W[:, 1]
        moment_W = np.sum(torque_W + _cross(X_bodies[:, :, 3] - p_Wcm, force_W), axis=0)
        out.force_B, out.moment_B = R_WB.T @ np.sum(force_W, axis=0), R_WB.T @ moment_W

    def _calc_strip_drag(self, context, output) -> None:
        air = self._airflow.Eval(context)  # (½ρcΔy·C_D·U)·U, only when asked: not on the per-step path
        output.SetFromVector(air.drag_factor * air.speed)

    def _calc_strip_force(self, context, output) -> None:
        forces, X = self._loads.Eval(context), self._airflow.Eval(context).X
        parts = (forces.chordwise, forces.normal) + ((forces.spanwise,) if self._options else ())
        components = np.stack(parts, axis=1)[:, :, None]  # (N, 2, 1): a_c, a_n (and a_a: (N, 3, 1))
        output.SetFromVector((X[self.strips.slot, :, :3] @ (self._force_axes_L @ components)).ravel())

    def _calc_bound_vortex(self, context, output) -> None:
        ends_W = self._airflow.Eval(context).X[self.strips.slot] @ self._vortex_ends_L  # (N, 3, 2)
        output.SetFromVector(np.swapaxes(ends_W, 1, 2).ravel())

    def state_space(self, context) -> AeroStateSpace:
        """A_ξ, B_ξ, C_ξ, D_ξ of the paper's eq. (1) at `context` (module docstring; ξ = [x1; x2], or
        [x1; x2; ζ] with the unsteady lifting line)."""
        air = self._airflow.Eval(context)
        n, speed = self._n, air.speed
        if self._wake_modes:
            return self._wake_state_space(air)
        K_w_U = self._downwash_matrix * speed[None, :]
        A = np.zeros((2 * n, 2 * n))
        B = np.zeros((2 * n, n))
        for k in range(2):
            rows = slice(k * n, (k + 1) * n)
            rate, amp = self._rate[k][:, None], self._amp[k, 0]
            for j in range(2):
                block = -amp * K_w_U - (np.diag(speed) if j == k else 0.0)
                A[rows, j * n:(j + 1) * n] = rate * block
            B[rows] = rate * amp * (np.diag(speed) - self._phi0 * K_w_U)
        lift_rows = (self._lift_factor * speed)[:, None] * self._gamma_matrix * speed[None, :]
        return AeroStateSpace(A, B, np.hstack([lift_rows, lift_rows]), self._phi0 * lift_rows,
                              air.alpha_hat.copy(), speed.copy())

    def _wake_state_space(self, air) -> AeroStateSpace:
        """`state_space` with the unsteady lifting line: A is the lag equations' M (it does not depend on α̂);
        c = B α̂ and the lifts C ξ + D α̂ from aero_kernels.wake_lag_equations and lag_state_loads."""
        n, speed, wake = self._n, air.speed, self._wake
        B = np.zeros((2 * n + self._wake_modes, n))
        for k in range(2):
            B[k * n:(k + 1) * n] = np.diag(self._wagner_gain[k] * speed)
        B[2 * n:] = (wake.rate * np.mean(speed))[:, None] * wake.fit * (self._phi0 * speed)[None, :]
        lift_scale = (self._lift_factor * speed)[:, None]
        lift_rows = lift_scale * self._gamma_matrix * speed[None, :]
        return AeroStateSpace(air.wagner_matrix.copy(), B, np.hstack([lift_rows, lift_rows, lift_scale * wake.gamma]),
                              self._phi0 * lift_rows, air.alpha_hat.copy(), speed.copy())


def periodic_lag_response(A: np.ndarray, forcing: np.ndarray, dt: float) -> np.ndarray:
    """The periodic solution of the lag states along a periodic motion sampled at n equal steps dt.

    Solves ξ̇ = A(t) ξ + b(t) with ξ(T) = ξ(0) for the trapezoidal discretisation of the samples
    A (n, m, m) and b = `forcing` (n, m) (e.g. `state_space(context)`'s A and B·y1 at each sample): the
    monodromy matrix Φ of one period gives ξ_0 = (I − Φ)⁻¹ c. Returns ξ_k, (n, m).
    """
    n, nx = forcing.shape
    eye = np.eye(nx)
    steps = []
    phi, c = eye.copy(), np.zeros(nx)
    for k in range(n):
        j = (k + 1) % n
        left = np.linalg.inv(eye - 0.5 * dt * A[j])
        m = left @ (eye + 0.5 * dt * A[k])
        d = left @ (0.5 * dt * (forcing[k] + forcing[j]))
        steps.append((m, d))
        phi, c = m @ phi, m @ c + d
    xi = np.zeros((n, nx))
    xi[0] = np.linalg.solve(eye - phi, c)
    for k in range(n - 1):
        m, d = steps[k]
        xi[k + 1] = m @ xi[k] + d
    return xi


def plant_steps_per_update(config: AeroConfig, plant_step: float, path: str = "aero") -> int:
    """k, the plant's steps per step of Σ_Aero (`config.update_period` / `plant_step`; 1 without a period).

    Raises:
        ConfigError: naming `path`.update_period if it is not a whole number of plant steps.
    """
    if config.update_period is None:
        return 1
    k = round(config.update_period / plant_step)
    if k < 1 or abs(config.update_period - k * plant_step) > 1e-9 * plant_step:
        raise ConfigError(f"{path}.update_period = {config.update_period!r} is invalid: must be a whole number "
                          f"of plant steps ({plant_step} s)")
    return k


def add_indicial_aero(builder: DiagramBuilder, plant: MultibodyPlant, config: AeroConfig | None = None,
                      strips: StripGeometry | None = None, connect_forces: bool = True,
                      geometry: ArmwingGeometry = ArmwingGeometry(),
                      planform: WingPlanform | None = None) -> IndicialAero:
    """Adds `IndicialAero` for a finalized plant and connects it: the plant's state in (Σ_Aero evaluates the
    strips' bodies' kinematics itself), the spatial forces out to the plant.

    Args:
        strips: default: the robot's strips (those of `planform`, default the model's default planform) on
            the plant's bodies f"{side}_humerus" and f"{side}_radius"; or any StripGeometry whose body
            indices are the plant's.
        connect_forces: also connect `spatial_forces` to the plant's applied-spatial-force input (False if
            other force sources must be multiplexed in first).
    The total moment is about the centre of mass of all the plant's bodies, in the body "body" (or in the
    strips' first body if the plant has no "body"). With `config.lag_integration` "plant_step" and a
    discrete plant, the lag states step with the plant (`IndicialAero`'s `time_step`), every
    `config.update_period` (a whole number of plant steps; default every step), half a plant step after it.

    Raises:
        ConfigError: `config.update_period` is not a whole number of the plant's steps.
    """
    if not plant.is_finalized():
        raise RuntimeError("add_indicial_aero needs a finalized MultibodyPlant")
    config = config if config is not None else AeroConfig()
    if strips is None:
        names = [f"{side}_{bone}" for side, _ in SIDES for bone in ("humerus", "radius")]
        strips = robot_strip_geometry(planform if planform is not None else WingPlanform(),
                                      {n: int(plant.GetBodyByName(n).index()) for n in names}, geometry)
    base = "body" if plant.HasBodyNamed("body") else plant.get_body(BodyIndex(strips.body_indices[0])).name()
    time_step = step_offset = None
    if config.lag_integration == "plant_step" and plant.time_step() > 0:
        time_step, step_offset = plant.time_step() * plant_steps_per_update(config, plant.time_step()), 0.5 * plant.time_step()
    aero = builder.AddSystem(IndicialAero(strips, config, MassModel.from_plant(plant, base), time_step=time_step,
                                          plant=plant, step_offset=step_offset))
    builder.Connect(plant.get_state_output_port(), aero.get_plant_state_input_port())
    if connect_forces:
        builder.Connect(aero.get_spatial_forces_output_port(), plant.get_applied_spatial_force_input_port())
    return aero
