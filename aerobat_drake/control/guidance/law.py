"""Guidance: the controllers' reference [roll, pitch, altitude] from the body's position along a path.

The `Guidance` LeafSystem takes the place of the scenario's reference steps when the scenario has a path
(paths.py). It samples the body's position `samples_per_cycle` times per wing beat (20 Hz at 10 Hz; the
cycle MPC reads its reference once per wing beat) and keeps its last wing beat of samples, so that its
velocity is the mean over that beat, v̄ = (p_k − p_{k−n})/T: the flapping swings the body's velocity
within every beat (its vertical velocity by about ±1 m/s, which a bank turns partly sideways), and a
beat's mean cancels that swing. From the closest point of the path s* (within a window of arc length
about its last progress, `PathGeometry.follow`), the signed cross-track error e (m, positive left of the path), the path's course
χ_p and curvature κ there, the course χ and speed V of v̄ (horizontal), ψ = χ − χ_p:

    lateral (Nelson, Barber, McLain and Beard, "Vector field path following for miniature air vehicles",
    IEEE Transactions on Robotics 23(3), 2007: the straight-line field, on the path's local tangent):
        χ_d  = χ_p − χ_∞ (2/π) atan(k_e e)                       the course the field asks for
        χ̇_d  = κ V cos ψ / (1 − κ e) − χ_∞ (2/π) k_e ė / (1 + (k_e e)²),  ė = V sin ψ
                                                                the field's own turning along the motion
        χ̇_c  = χ̇_d + k_χ (χ_d − χ) − k_I σ,   σ = ∫ e dt        the turn rate asked for
        roll = −atan(V χ̇_c / (η g)),  |roll| ≤ φ_max            (positive roll turns right: a negative χ̇)
        moved from the last command at most bank_rate_limit per second
    vertical:  altitude = z(s* + V t_z), the path's altitude a little ahead
    pitch:     the flight's trimmed mean pitch, held

On the path (e = 0, ψ = 0) the turn rate is the path's, κV, and the bank the coordinated turn's feed-forward
atan(V²κ/(η g)) (η = 1: atan(V χ̇_path / g)); κ is taken `lead_time` ahead, so that the bank is building
as the path begins to turn. Linearised about the path, ë + (c V + k_χ) ė + k_χ c V e = 0 (c = 2χ_∞k_e/π):
the field's derivative term makes the loop critically damped or slower for any gains, with the roots
−cV and −k_χ; the integral of the cross-track error takes out what the robot's turn leaves (its bank settles
short of the command, and it turns slower than the coordinated turn of the bank it reaches: η, measured on
the model). The integral stops while the bank is at its limit and, in magnitude, at half the turn rate the
bank limit allows at the design speed (anti-windup). The rate limit keeps the robot from the large steps
of its roll reference that tumble it (a turn's entry or exit: the feed-forward steps with the curvature).
Beyond the path's end the guidance follows its straight continuation.

Config `GuidanceConfig` (a path's `guidance` field); the LeafSystem `Guidance`; `make_guidance` builds it
for a scenario; `guidance_step` is its update as a plain function.
"""

import dataclasses
import math
import typing

import numpy as np
from pydrake.systems.framework import Context, DiscreteValues, LeafSystem

from aerobat_drake.config import ConfigError, check_positive, check_range
from aerobat_drake.flight.trim_file import free_flight

GRAVITY = 9.81
"""g, m/s² (the plant's gravity)."""
MIN_SPEED = 0.5
"""The speed below which the laws take V = MIN_SPEED, m/s (a robot that barely moves has no course)."""


@dataclasses.dataclass
class GuidanceConfig:
    """The guidance law's settings (module docstring; SI units, radians)."""

    bank_limit: float = math.radians(18.75)
    """φ_max, the largest roll commanded, rad: the largest roll reference under which the cycle MPC holds a
    steady bank on the model (docs/paths.md)."""
    speed: typing.Optional[float] = None
    """The speed the path's turns are checked at, m/s (a turn tighter than V²/(g tan φ_max) is an error);
    None: the trimmed free flight's horizontal speed (models/trim.json)."""
    samples_per_cycle: int = 2
    """Samples per wing beat (of the generator's frequency): the guidance's period is the beat over this."""
    approach_angle: float = math.radians(45.0)
    """χ_∞, the course the field asks for far from the path, relative to it, rad (≤ 90°)."""
    cross_track_gain: float = 1.0
    """k_e, 1/m: at e = 1/k_e the field asks for half the approach angle."""
    course_gain: float = 1.2
    """k_χ, the course loop's gain, 1/s."""
    integral_gain: float = 0.15
    """k_I, the turn rate per metre-second of the cross-track error's integral, rad/(m·s²)."""
    turn_efficiency: float = 0.75
    """η, the share of the coordinated turn rate g tan φ / V that the robot turns at when commanded φ
    (measured on the model: 0.75 for steady banks of 12.5–18.75°; docs/paths.md)."""
    bank_rate_limit: float = math.radians(25.0)
    """The fastest change of the roll command, rad/s: on the throttled flight a step of the roll reference
    from 18.75° to 0 tumbles the robot, the same change over 0.8 s does not (docs/paths.md)."""
    lead_time: float = 0.45
    """t_lead: the curvature is taken V·t_lead ahead of the closest point, s: about the bank's response
    time (0.25 s to 63 %) and half the time the rate limit takes to a 15° bank (0.3 s). Measured on a 4 m
    circle, 0.3 s turns in and out late (0.09 m outside at the entry, 0.24 m past the exit), 0.6 s early
    (0.17 m inside, 0.14 m)."""
    altitude_lead_time: float = 0.5
    """t_z: the altitude reference is the path's V·t_z ahead of the closest point, s."""

    def validate(self, path: str) -> None:
        check_range(f"{path}.bank_limit", self.bank_limit, math.radians(1.0), math.radians(60.0))
        if self.speed is not None:
            check_positive(f"{path}.speed", self.speed)
        if isinstance(self.samples_per_cycle, bool) or not isinstance(self.samples_per_cycle, int) or \
                not 1 <= self.samples_per_cycle <= 100:
            raise ConfigError(f"{path}.samples_per_cycle = {self.samples_per_cycle!r} is invalid: must be an integer "
                              "in [1, 100]")
        check_range(f"{path}.approach_angle", self.approach_angle, 0.0, math.pi / 2)
        for name in ("cross_track_gain", "course_gain", "turn_efficiency"):
            check_positive(f"{path}.{name}", getattr(self, name))
        check_range(f"{path}.turn_efficiency", self.turn_efficiency, 0.05, 2.0)
        check_positive(f"{path}.bank_rate_limit", self.bank_rate_limit)
        for name in ("integral_gain", "lead_time", "altitude_lead_time"):
            check_range(f"{path}.{name}", getattr(self, name), 0.0, 10.0)

    def design_speed(self) -> float:
        """The speed the turns are checked at, m/s: `speed`, or the trimmed free flight's."""
        if self.speed is not None:
            return self.speed
        return float(np.linalg.norm(free_flight()["mean_velocity"][:2]))

    def min_turn_radius(self) -> float:
        """V²/(η g tan φ_max) at the design speed, m: the tightest turn whose bank the guidance asks for
        within the bank limit (η = 1: the coordinated turn's)."""
        return self.design_speed()**2 / (self.turn_efficiency * GRAVITY * math.tan(self.bank_limit))

    def min_turn_radius_reason(self) -> str:
        """How `min_turn_radius` follows, for messages."""
        return (f"V²/(η g tan φ_max) with the bank limit φ_max = {math.degrees(self.bank_limit):.4g}° and the turn "
                f"efficiency η = {self.turn_efficiency:g} at {self.design_speed():.3g} m/s")


@dataclasses.dataclass(frozen=True)
class GuidanceCommand:
    """One guidance update's result (module docstring)."""

    roll: float
    """The roll reference, rad (saturated at the bank limit)."""
    altitude: float
    """The altitude reference, m (z of W)."""
    progress: float
    """s*, the closest point's arc length, m."""
    cross_track: float
    """e, m (positive: the body is left of the path)."""
    integral_rate: float
    """dσ/dt, m: e, or 0 while the bank is at its limit and e would drive it further (anti-windup)."""
    unsaturated_roll: float
    """The roll the law asks for before the bank limit, rad."""


def _wrap(angle: float) -> float:
    """`angle` in [−π, π), rad."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


def guidance_step(config: GuidanceConfig, geometry, position, velocity, progress: float,
                  integral: float) -> GuidanceCommand:
    """The guidance law of the module docstring at the body's position p_W (m) and velocity v̄_W (m/s, its
    mean over the last wing beat), the last progress s (m) and the integral σ of the cross-track error
    (m·s)."""
    s, e = geometry.follow(position, progress)
    chi_p = geometry.course(s)
    horizontal = math.hypot(velocity[0], velocity[1])
    chi = math.atan2(velocity[1], velocity[0]) if horizontal > 0 else chi_p
    speed = max(horizontal, MIN_SPEED)
    psi = _wrap(chi - chi_p)
    kappa = geometry.curvature(s + speed * config.lead_time)
    field = config.approach_angle * 2 / math.pi
    offset = -field * math.atan(config.cross_track_gain * e)
    e_rate = speed * math.sin(psi)
    path_rate = kappa * speed * math.cos(psi) / max(1.0 - kappa * e, 0.1)
    field_rate = -field * config.cross_track_gain * e_rate / (1.0 + (config.cross_track_gain * e)**2)
    turn_rate = path_rate + field_rate + config.course_gain * _wrap(offset - psi) - config.integral_gain * integral
    unsaturated = -math.atan(speed * turn_rate / (config.turn_efficiency * GRAVITY))
    roll = float(np.clip(unsaturated, -config.bank_limit, config.bank_limit))
    # More σ (e > 0) lowers the turn rate and raises the roll: it stops while that pushes the roll past its limit.
    winding = (unsaturated > config.bank_limit and e > 0) or (unsaturated < -config.bank_limit and e < 0)
    return GuidanceCommand(roll=roll, altitude=float(geometry.altitude(s + speed * config.altitude_lead_time)),
                           progress=s, cross_track=e, integral_rate=0.0 if winding else e,
                           unsaturated_roll=unsaturated)


class Guidance(LeafSystem):
    """The guidance of the module docstring as a LeafSystem, named "guidance".

    Input port ``position_W`` (3): p_WB, the body's centre of mass in W, m. Output port ``reference`` (3):
    [roll, pitch (rad), altitude (m)] (the controllers' reference input, control/ports.py), from discrete
    state, so not direct-feedthrough. Discrete state, updated every `period` from t = 0: the reference; the
    progress s (m) and the integral σ (m·s); the last `samples_per_cycle` position samples, oldest first.
    Before t = 0 the body is taken to have flown at its initial velocity (the first update's velocity is
    `initial_velocity`) with its wings level. Each update moves the roll command at most
    `bank_rate_limit`·period.

    Args:
        geometry: the path's (paths.py).
        period: s, a wing beat over `config.samples_per_cycle`.
        pitch: the pitch reference, rad (Drake RollPitchYaw: positive nose down).
        initial_position: the body's at t = 0, m in W.
        initial_velocity: the body's at t = 0, m/s in W.
    """

    def __init__(self, geometry, config: GuidanceConfig, period: float, pitch: float,
                 initial_position, initial_velocity):
        super().__init__()
        config.validate("guidance")
        check_positive("period", period)
        self.set_name("guidance")
        self.geometry, self.config, self.period = geometry, config, period
        self._samples = config.samples_per_cycle
        p0, v0 = np.asarray(initial_position, dtype=float), np.asarray(initial_velocity, dtype=float)
        start, _ = geometry.closest(p0)
        first = guidance_step(config, geometry, p0, v0, start, 0.0)
        # |k_I σ| at most half the turn rate of the bank limit at the design speed.
        self._integral_limit = (0.5 * config.turn_efficiency * GRAVITY * math.tan(config.bank_limit)
                                / (config.design_speed() * config.integral_gain)) if config.integral_gain > 0 else 0.0
        self._position = self.DeclareVectorInputPort("position_W", 3)
        self._command = self.DeclareDiscreteState([self._rate_limited(first.roll, 0.0), pitch, first.altitude])
        self._progress = self.DeclareDiscreteState([start, 0.0])
        history = [p0 - j * period * v0 for j in range(self._samples, 0, -1)]
        self._history = self.DeclareDiscreteState(np.concatenate(history))
        self.DeclareStateOutputPort("reference", self._command)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def _rate_limited(self, roll: float, last_roll: float) -> float:
        """`roll` moved at most bank_rate_limit·period from `last_roll` (rad)."""
        step = self.config.bank_rate_limit * self.period
        return float(np.clip(roll, last_roll - step, last_roll + step))

    def get_position_input_port(self):
        return self._position

    def progress(self, context: Context) -> tuple[float, float]:
        """(s, σ): the progress along the path (m) and the cross-track error's integral (m·s)."""
        s, integral = context.get_discrete_state(self._progress).get_value()
        return float(s), float(integral)

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        p = self._position.Eval(context)
        history = context.get_discrete_state(self._history).get_value().reshape(self._samples, 3)
        velocity = (p - history[0]) / (self._samples * self.period)
        s, integral = self.progress(context)
        step = guidance_step(self.config, self.geometry, p, velocity, s, integral)
        integral = float(np.clip(integral + self.period * step.integral_rate, -self._integral_limit,
                                 self._integral_limit))
        last_roll, pitch, _ = context.get_discrete_state(self._command).get_value()
        discrete_state.get_mutable_vector(self._command).SetFromVector(
            [self._rate_limited(step.roll, last_roll), pitch, step.altitude])
        discrete_state.get_mutable_vector(self._progress).SetFromVector([step.progress, integral])
        discrete_state.get_mutable_vector(self._history).SetFromVector(np.concatenate([history[1:].ravel(), p]))


def make_guidance(scenario) -> Guidance:
    """The Guidance of `scenario`'s path: sampling `samples_per_cycle` times per wing beat of the generator's
    frequency, holding the reference's initial pitch (the trimmed flight's mean pitch by default), from the
    scenario's initial position and velocity."""
    path = scenario.path
    period = 1.0 / (scenario.generator.frequency * path.guidance.samples_per_cycle)
    return Guidance(path.geometry(), path.guidance, period, scenario.reference.initial_pitch,
                    scenario.initial.position, scenario.initial.velocity)
