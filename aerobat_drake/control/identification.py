"""Identification of the prediction model from the full model (kinematics + plant + indicial aerodynamics).

The coefficients C_k of the moment map (:mod:`aerobat_drake.control.moment_map`) are fitted by least squares to
moments sampled from the project's full model by ``scripts/identify_prediction_model.py``, which writes
them, with the inertia, the nominal lengths and the fit residuals, to a versioned JSON file
(``models/prediction_model.json``). Nothing in it is hand-tuned; the number of harmonics and the sampling
are recorded in the file.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np

from aerobat_drake.aero.indicial_aero import periodic_lag_response
from aerobat_drake.control.moment_map import NUM_MOMENT_INPUTS, LengthSplines, fit_moment_map_on_grid
from aerobat_drake.control.prediction import PredictionModel
from aerobat_drake.control.state import LENGTHS_MAX, LENGTHS_MIN, LENGTHS_NOMINAL, NUM_REGULATORS


@dataclasses.dataclass
class IdentificationConfig:
    """Settings of :func:`identify` (SI units, radians)."""

    forward_speed: float = 2.0
    """Flight speed relative to still air at the trim point, horizontal, m/s."""
    climb_rate: float = 0.0
    """Its vertical speed, m/s (0: level flight): the air's velocity relative to the body is
    −[forward_speed, 0, climb_rate] in W."""
    pitch: float = math.radians(-10.0)
    """Body pitch at the trim point, rad (the paper's −10° reference: nose up)."""
    samples_per_cycle: int = 120
    """Time samples of one crank cycle (the periodic lag solution uses the trapezoidal rule on them)."""
    harmonics: int = 12
    """K, harmonics of the crank angle in the moment map (the regulators' effect on the moment changes
    sharply within a cycle: at K = 6 the fit leaves 20–30 % of the roll and yaw response)."""
    steps: list[float] = dataclasses.field(default_factory=lambda: [5e-4] * 6 + [0.02] * 6 + [0.5] * 3 + [0.2] * 3)
    """Central-difference steps of x = [L − L_nom (m), L̇ (m/s), ω_B (rad/s), v_B − v_B0 (m/s)]."""
    stroke_fractions: list[float] = dataclasses.field(default_factory=lambda: [0.02, 0.15, 0.35, 0.6, 0.8, 0.98])
    """Each regulator alone is also set to these fractions of its stroke (the spline levels)."""
    regulator_lengths: list[float] = dataclasses.field(default_factory=list)
    """L_nom, the regulator lengths the map is expanded about (m): empty for the linkage's nominal lengths,
    3 values for both wings alike (a symmetric trim), or all 6."""
    joint_reach: float = 0.15
    """The three regulators of each wing are also set together to every combination of {−r, 0, +r} of the
    way from nominal to each end of their strokes that moves at least two of them (20 per wing, for the
    interaction terms). The interactions are fitted near nominal: a reach of 0.4 halves the accuracy
    there (tested at 1–1.5 mm) for little gain farther out."""

    def validate(self, path: str) -> None:
        from aerobat_drake.config import ConfigError, check_length, check_positive, check_range

        check_positive(f"{path}.forward_speed", self.forward_speed)
        check_range(f"{path}.climb_rate", self.climb_rate, -self.forward_speed, self.forward_speed)
        check_range(f"{path}.pitch", self.pitch, -math.pi / 3, math.pi / 3)
        if not (isinstance(self.samples_per_cycle, int) and self.samples_per_cycle >= 24):
            raise ConfigError(f"{path}.samples_per_cycle = {self.samples_per_cycle!r} is invalid: must be an integer >= 24")
        if not (isinstance(self.harmonics, int) and 0 <= 2 * self.harmonics + 1 <= self.samples_per_cycle):
            raise ConfigError(f"{path}.harmonics = {self.harmonics!r} is invalid: must be an integer with "
                             f"2K + 1 <= samples_per_cycle")
        check_length(f"{path}.steps", self.steps, NUM_MOMENT_INPUTS)
        for i, s in enumerate(self.steps):
            check_positive(f"{path}.steps[{i}]", s)
        for i, f in enumerate(self.stroke_fractions):
            check_range(f"{path}.stroke_fractions[{i}]", f, 0.0, 1.0)
        check_range(f"{path}.joint_reach", self.joint_reach, 0.0, 1.0)
        if len(self.regulator_lengths) not in (0, 3, 6):
            raise ConfigError(f"{path}.regulator_lengths = {self.regulator_lengths!r} is invalid: give 0, 3 or 6 lengths")
        for i, (value, low, high) in enumerate(zip(self.lengths_nominal(), LENGTHS_MIN, LENGTHS_MAX)):
            check_range(f"{path}.regulator_lengths (as L[{i}])", value, low, high)

    def lengths_nominal(self) -> np.ndarray:
        """L_nom (6), m."""
        lengths = np.asarray(self.regulator_lengths, dtype=float)
        if lengths.size == 0:
            return LENGTHS_NOMINAL.copy()
        return np.concatenate([lengths, lengths]) if lengths.size == 3 else lengths


class FullModelMoments:
    """The full model's moment about the robot's CoM over one crank cycle in a prescribed, periodic motion.

    The plant (plant.py) places every body for a crank angle φ, the regulator lengths L and rates L̇
    (`AerobatPlant.set_posture`) and the body's attitude and spatial velocity; `IndicialAero` (aero/indicial_aero.py)
    gives the moment about the CoM of all bodies, in B. The Wagner lag states obey the linear
    time-periodic ξ̇ = A_ξ(t) ξ + B_ξ(t) y1(t) along the motion; their periodic solution ξ(0) = ξ(T) is
    found exactly for the trapezoidal discretisation on the samples (monodromy), so each moment is the
    periodic steady state of the flow, not a transient.
    """

    derivation = ("central differences of the full model's periodic moment about the CoM at each of "
                  "samples_per_cycle crank angles, the body in steady motion; least-squares Fourier fit "
                  "(aerobat_drake.control.identification)")

    def __init__(self, regulators=None, generator=None, plant_config=None, aero_config=None,
                 config: IdentificationConfig | None = None):
        from pydrake.systems.framework import DiagramBuilder

        from aerobat_drake.aero.indicial_aero import AeroConfig, add_indicial_aero
        from aerobat_drake.robot.generator import GeneratorConfig
        from aerobat_drake.robot.plant import PlantConfig, add_aerobat
        from aerobat_drake.robot.regulators import RegulatorConfig

        self.config = config if config is not None else IdentificationConfig()
        self.config.validate("identification")
        self.regulators = regulators if regulators is not None else RegulatorConfig()
        self.generator = generator if generator is not None else GeneratorConfig()
        builder = DiagramBuilder()
        self.aerobat = add_aerobat(builder, plant_config if plant_config is not None else PlantConfig())
        self.aero = add_indicial_aero(builder, self.aerobat.plant,
                                      aero_config if aero_config is not None else AeroConfig(), connect_forces=False,
                                      planform=self.aerobat.config.model.planform)
        self.diagram = builder.Build()
        self._context = self.diagram.CreateDefaultContext()
        self._plant_context = self.aerobat.plant.GetMyMutableContextFromRoot(self._context)
        self._aero_context = self.aero.GetMyMutableContextFromRoot(self._context)
        n = self.config.samples_per_cycle
        self.period = 1.0 / self.generator.frequency
        self.times = self.period * np.arange(n) / n
        self.phases = self.generator.initial_crank_angle + self.generator.crank_rate * self.times
        from pydrake.math import RollPitchYaw

        self.R_WB = RollPitchYaw(0.0, self.config.pitch, 0.0).ToRotationMatrix()
        self.air_velocity_nominal = self.R_WB.inverse() @ np.array([self.config.forward_speed, 0.0,
                                                                     self.config.climb_rate])
        self.lengths_nominal = self.config.lengths_nominal()
        self._posture_cache: dict[tuple, list] = {}
        self._rate_columns = None

    def _postures(self, lengths) -> list[tuple[np.ndarray, np.ndarray]]:
        """(q, v) of the plant at each sample for lengths L held (L̇ = 0), cached."""
        key = tuple(np.round(np.asarray(lengths, dtype=float), 12))
        if key not in self._posture_cache:
            plant, context = self.aerobat.plant, self._plant_context
            out = []
            for phase in self.phases:
                self.aerobat.set_posture(context, phase, lengths, self.generator.crank_rate, np.zeros(6))
                out.append((plant.GetPositions(context).copy(), plant.GetVelocities(context).copy()))
            self._posture_cache[key] = out
        return self._posture_cache[key]

    def _length_rate_columns(self) -> np.ndarray:
        """∂v/∂L̇_j at each nominal-length sample: (samples, nv, 6) (v is linear in the rates)."""
        if self._rate_columns is None:
            plant, context = self.aerobat.plant, self._plant_context
            cols = np.zeros((len(self.phases), plant.num_velocities(), 6))
            for k, phase in enumerate(self.phases):
                for j in range(6):
                    self.aerobat.set_posture(context, phase, self.lengths_nominal, 0.0, np.eye(6)[j])
                    cols[k, :, j] = plant.GetVelocities(context)
            body_dofs = self._body_velocity_indices()
            cols[:, body_dofs, :] = 0.0
            self._rate_columns = cols
        return self._rate_columns

    def _body_velocity_indices(self) -> list[int]:
        body = self.aerobat.body
        start = body.floating_velocities_start_in_v() if body.is_floating_base_body() else 0
        return list(range(start, start + 6)) if body.is_floating_base_body() else []

    def inertia(self) -> np.ndarray:
        """The robot's rotational inertia about its CoM in B, mean over the nominal cycle, kg·m²."""
        plant, context = self.aerobat.plant, self._plant_context
        body = self.aerobat.body
        bodies = [plant.get_body(i).index() for i in plant.GetBodyIndices(self.aerobat.model_instance)]
        total = np.zeros((3, 3))
        for q, _ in self._postures(self.lengths_nominal):
            plant.SetPositions(context, q)
            M_BBo_B = plant.CalcSpatialInertia(context, body.body_frame(), bodies)
            total += M_BBo_B.Shift(M_BBo_B.get_com()).CalcRotationalInertia().CopyToFullMatrix3()
        return total / len(self.phases)

    def cycle_moments(self, x) -> np.ndarray:
        """The periodic moment over one cycle (samples, 3), N·m, for fixed moment-map inputs x (18)."""
        from pydrake.math import RigidTransform
        from pydrake.multibody.math import SpatialVelocity

        x = np.asarray(x, dtype=float)
        plant, pc, ac, aero = self.aerobat.plant, self._plant_context, self._aero_context, self.aero
        lengths = self.lengths_nominal_for(x)
        postures = self._postures(lengths)
        rate_columns = self._length_rate_columns() if np.any(x[6:12]) else None
        R = self.R_WB.matrix()
        X_WB = RigidTransform(self.R_WB, np.zeros(3))
        V_WB = SpatialVelocity(R @ x[12:15], R @ (self.air_velocity_nominal + x[15:18]))
        n = len(self.phases)
        nx = aero.num_lag_states()
        A, forcing = np.zeros((n, nx, nx)), np.zeros((n, nx))

        def set_sample(k):
            q, v = postures[k]
            if rate_columns is not None:
                v = v + rate_columns[k] @ x[6:12]
            plant.SetPositions(pc, q)
            plant.SetVelocities(pc, v)
            self.aerobat.set_body_state(pc, X_WB, V_WB)

        for k in range(n):
            set_sample(k)
            ss = aero.state_space(ac)
            A[k], forcing[k] = ss.A, ss.B @ ss.y1
        xi = periodic_lag_response(A, forcing, self.period / n)
        moments = np.zeros((n, 3))
        for k in range(n):
            set_sample(k)
            aero.set_lag_state(ac, xi[k])
            moments[k] = aero.get_total_moment_output_port().Eval(ac)
        return moments

    def lengths_nominal_for(self, x) -> np.ndarray:
        """L = L_nom + d for moment-map inputs x, m."""
        return self.lengths_nominal + np.asarray(x)[0:6]

    def samples(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(points (P, 18), moments (P, samples, 3)): the periodic moment over the cycle (at `phases`) of
        every point of :func:`sample_points` (105 cycles by default)."""
        points = np.array(sample_points(self.config, self.regulators.stroke_limits(), self.lengths_nominal))
        return points, np.stack([self.cycle_moments(x) for x in points])


class FlightCycleMoments:
    """The full model's cycle-mean moment about the CoM in its own flight, for a cycle-averaged moment map.

    Each sample is one flap cycle of the whole cascade (flap_cycle.FlapCycleMap: plant, aerodynamics,
    regulator servos; the body free or on its stand) from the start of a periodic flight `flight`, with the
    moment-map inputs x applied at the cycle's start: the regulators set to L_nom + d and moving at L̇ (their
    servos then hold L_nom + d), the body's angular velocity changed by ω_B, and the air's velocity
    relative to the body by v_B − v_B0 (as a change of the wind, which leaves the body's own motion as it
    is). The cycle-mean moment is the robot's mean inertia times its mean angular acceleration over the
    cycle, I (ω_B(T) − ω_B(0)) / T. Unlike `FullModelMoments`, whose body moves steadily, the body here
    bobs and pitches with every wing beat as it does in flight, which changes the wings' airflow (the
    mean lift of the free robot is about a third lower than that of a steadily moving one).

    The map it gives is a cycle mean (one sample per cycle: `harmonics` must be 0). Angular velocities
    about a stand's locked axes cannot change, and their moments come out zero.
    """

    derivation = ("the full model's cycle-mean angular acceleration over one flap cycle of its own flight "
                  "(flap_cycle.FlapCycleMap) from a periodic flight, inputs applied at the cycle's start, "
                  "times the mean inertia; least-squares fit of the cycle-mean map "
                  "(aerobat_drake.control.identification)")

    def __init__(self, cycle_map, flight, config: IdentificationConfig | None = None):
        from pydrake.math import RollPitchYaw

        self.config = config if config is not None else IdentificationConfig(harmonics=0)
        if self.config.harmonics != 0:
            raise ValueError("FlightCycleMoments samples cycle means: identification.harmonics must be 0")
        self.config.validate("identification")
        self.cycle_map, self.flight = cycle_map, flight
        scenario = cycle_map.scenario
        self.regulators, self.generator = scenario.regulators, scenario.generator
        self.period = cycle_map.period
        self.phases = np.array([self.generator.initial_crank_angle])
        self.lengths_nominal = np.tile(np.asarray(flight.regulator_lengths, dtype=float), 2)
        self._R_WB = RollPitchYaw(0.0, flight.mean_pitch, 0.0).ToRotationMatrix().matrix()
        self._wind = np.asarray(scenario.wind, dtype=float)
        self.air_velocity_nominal = self._R_WB.T @ (np.asarray(flight.mean_velocity) - self._wind)
        self._inertia = FullModelMoments(self.regulators, self.generator, scenario.plant, scenario.aero,
                                         IdentificationConfig(regulator_lengths=list(flight.regulator_lengths),
                                                              samples_per_cycle=24, harmonics=0)).inertia()

    def inertia(self) -> np.ndarray:
        """The robot's rotational inertia about its CoM in B, mean over the nominal cycle, kg·m²."""
        return self._inertia

    def cycle_moments(self, x) -> np.ndarray:
        """The cycle-mean moment (1, 3), N·m, for moment-map inputs x (18) applied at the cycle's start."""
        x = np.asarray(x, dtype=float)
        cycle_map, flight = self.cycle_map, self.flight
        state = np.array(flight.state, dtype=float)
        state[2:5] += x[12:15]
        lengths = self.lengths_nominal + x[0:6]
        result = cycle_map.run(state, lengths, flight.xi, rates=x[6:12], wind=self._wind - self._R_WB @ x[15:18])
        return (self._inertia @ (result.state[2:5] - state[2:5]) / self.period)[None, :]

    def lengths_nominal_for(self, x) -> np.ndarray:
        """L = L_nom + d for moment-map inputs x, m."""
        return self.lengths_nominal + np.asarray(x)[0:6]

    def samples(self) -> tuple[np.ndarray, np.ndarray]:
        """(points (P, 18), moments (P, 1, 3)) at every point of :func:`sample_points`."""
        points = np.array(sample_points(self.config, self.regulators.stroke_limits(), self.lengths_nominal))
        return points, np.stack([self.cycle_moments(x) for x in points])


def length_levels(config: IdentificationConfig, strokes=(LENGTHS_MIN, LENGTHS_MAX), nominal=None) -> tuple:
    """Levels of d = L − L_nom per regulator (m): 0, ± the central-difference step (where it stays inside the
    stroke: a nominal length at a stroke end has a one-sided level), and the configured fractions of the
    stroke, dropping stroke levels within half a step of another level."""
    lower, upper = strokes
    nominal = config.lengths_nominal() if nominal is None else np.asarray(nominal, dtype=float)
    out = []
    for j in range(NUM_REGULATORS):
        step = config.steps[j]
        levels = [d for d in (-step, 0.0, step) if lower[j] - 1e-12 <= nominal[j] + d <= upper[j] + 1e-12]
        for f in config.stroke_fractions:
            d = lower[j] + f * (upper[j] - lower[j]) - nominal[j]
            if min(abs(d - v) for v in levels) > 0.5 * step:
                levels.append(d)
        out.append(np.array(sorted(levels)))
    return tuple(out)


def interaction_limits(config: IdentificationConfig, strokes=(LENGTHS_MIN, LENGTHS_MAX), nominal=None) -> np.ndarray:
    """c = 1.5 × the farthest joint sample of each regulator from nominal (m): the interactions saturate
    beyond the region where they were identified."""
    lower, upper = strokes
    nominal = config.lengths_nominal() if nominal is None else np.asarray(nominal, dtype=float)
    return 1.5 * config.joint_reach * np.maximum(upper - nominal, nominal - lower)


def sample_points(config: IdentificationConfig, strokes=(LENGTHS_MIN, LENGTHS_MAX), nominal=None) -> list[np.ndarray]:
    """The identification's moment-map inputs x: the nominal point, ± each input in turn (central
    differences), each regulator alone at its other :func:`length_levels`, and the regulators of each
    wing together (`joint_reach`); the lengths kept inside the strokes (a flight may sit within a step of
    a stroke end; its differences there are one-sided)."""
    nominal = config.lengths_nominal() if nominal is None else np.asarray(nominal, dtype=float)
    steps = np.asarray(config.steps, dtype=float)
    points = [np.zeros(NUM_MOMENT_INPUTS)]
    for j in range(NUM_MOMENT_INPUTS):
        for sign in (1.0, -1.0):
            x = np.zeros(NUM_MOMENT_INPUTS)
            x[j] = sign * steps[j]
            points.append(x)
    for j, levels in enumerate(length_levels(config, strokes, nominal)):
        for d in levels:
            if abs(d) > 1.5 * steps[j]:
                x = np.zeros(NUM_MOMENT_INPUTS)
                x[j] = d
                points.append(x)
    lower, upper = strokes
    for w in range(2):
        for signs in itertools.product((-1, 0, 1), repeat=3):
            if sum(1 for sign in signs if sign) < 2:
                continue
            x = np.zeros(NUM_MOMENT_INPUTS)
            for j, sign in zip(range(3 * w, 3 * w + 3), signs):
                end = upper[j] if sign > 0 else lower[j]
                x[j] = config.joint_reach * (end - nominal[j]) if sign else 0.0
            points.append(x)
    for x in points:
        x[0:6] = np.clip(x[0:6], lower - nominal, upper - nominal)
    return points


def identify(sampler: FullModelMoments | None = None) -> tuple[PredictionModel, dict]:
    """Identifies the prediction model from the full model (deterministic: no random numbers).

    Returns the model (with the regulators' and the generator's parameters) and the metadata written to
    the data file: settings, fit statistics and the one-cycle validation error
    (:func:`validation_error`).
    """
    sampler = sampler if sampler is not None else FullModelMoments()
    cfg = sampler.config
    points, moments = sampler.samples()
    strokes = sampler.regulators.stroke_limits()
    nominal = sampler.lengths_nominal
    splines = LengthSplines(length_levels(cfg, strokes, nominal), interaction_limits(cfg, strokes, nominal))
    moment_map, stats = fit_moment_map_on_grid(sampler.phases, points, moments, cfg.harmonics, splines)
    lower, upper = sampler.regulators.stroke_limits()
    model = PredictionModel(
        moment_map=moment_map, inertia=sampler.inertia(), natural_frequency=sampler.regulators.natural_frequency,
        damping_ratio=sampler.regulators.damping_ratio, crank_frequency=sampler.generator.frequency,
        lengths_nominal=nominal, air_velocity_nominal=sampler.air_velocity_nominal, lengths_min=lower,
        lengths_max=upper, crank_angle_initial=sampler.generator.initial_crank_angle)
    lengths = np.clip(nominal + VALIDATION_POINT[0:6], lower, upper)
    validation = validation_error(model, sampler, np.concatenate([lengths - nominal, VALIDATION_POINT[6:]]))
    metadata = {
        "generated_by": "scripts/identify_prediction_model.py",
        "derivation": sampler.derivation,
        "settings": dataclasses.asdict(cfg),
        "fit": stats,
        "validation": validation,
    }
    return dataclasses.replace(model, metadata=metadata), metadata


VALIDATION_POINT = np.array([1.5e-3, -0.5e-3, 0.4e-3, 0.6e-3, 0.8e-3, -0.3e-3,
                             0.01, -0.01, 0.005, -0.005, 0.01, 0.0,
                             0.3, -0.2, 0.1, 0.1, 0.0, -0.1])
"""A point off the identification samples (all 18 inputs at once: mm-scale asymmetric lengths, rates,
body rates and a gust), at which the one-cycle moment prediction is checked against the full model."""


def validation_error(model: PredictionModel, sampler: FullModelMoments, x=VALIDATION_POINT) -> dict:
    """One-cycle moment prediction error of `model` against the full model at moment-map inputs x.

    Returns rms error and rms moment per axis (N·m), their ratio, and the error of the cycle mean.
    """
    full = sampler.cycle_moments(x)
    predicted = model.moment_map.moment(sampler.phases, np.tile(np.asarray(x, dtype=float), (len(sampler.phases), 1)))
    error = predicted - full
    rms_error = np.sqrt(np.mean(error**2, axis=0))
    rms_full = np.sqrt(np.mean(full**2, axis=0))
    return {
        "x": np.asarray(x, dtype=float).tolist(),
        "rms_error_Nm": rms_error.tolist(),
        "rms_full_Nm": rms_full.tolist(),
        "relative_rms_error": (rms_error / np.maximum(rms_full, 1e-300)).tolist(),
        "mean_full_Nm": full.mean(axis=0).tolist(),
        "mean_error_Nm": error.mean(axis=0).tolist(),
    }


def orbit_deviation_model(model: PredictionModel, history) -> tuple[PredictionModel, dict]:
    """The prediction model made a deviation model about a periodic flight: its zero-order moment M0(φ)
    changed so that on the flight's own within-cycle history it gives the flight's own angular acceleration.

    `history` (J + 1, 8): the periodic flight's [roll, pitch, ω_B, v_H] at the crank angles
    φ_j = φ_init + 2πj/J, j = 0 … J (flight.periodic_orbit; its last row the cycle's end), with the
    regulators at the model's L_nom. Its angular velocity ω*(φ) is fitted by the model's Fourier basis (K
    harmonics); the robot's effective moment along it is M*(φ) = I ω̇* + ω* × Iω* (the mean inertia I: what
    the prediction model's rigid body needs to follow ω*, the wings' reaction on the body included), and
    M0(φ) gains the Fourier fit of M*(φ) − M(φ, x*(φ)) with x* = [0, 0, ω*(φ), 0]: the lengths at L_nom, at
    rest, and the air velocity at v_B0. So the model is, to first order,

        M(φ, x) = M*(φ) + C_ω(φ)(ω_B − ω*(φ)) + C_v(φ)(v_B − v_B0) + (the lengths' terms),

    the sensitivities C those identified on the steadily moving body; its air-velocity input is v_B0 plus
    the deviation from the flight's own v*_B(φ) (control/cascade.py), not the bobbing body's instantaneous
    air velocity.

    Returns the model and the anchoring's statistics: the RMS of ω* and of its Fourier fit's residual
    (rad/s), of M* and of the correction (N·m), per axis.
    """
    from aerobat_drake.control.moment_map import MomentMap, fourier_bases

    history = np.asarray(history, dtype=float)[:-1]
    samples = len(history)
    phases = model.crank_angle_initial + 2 * math.pi * np.arange(samples) / samples
    harmonics = model.moment_map.harmonics
    bases = fourier_bases(phases, harmonics, 1)
    omega = history[:, 2:5]
    fit = np.linalg.lstsq(bases[0], omega, rcond=None)[0]
    omega_fit, omega_dot = bases[0] @ fit, model.phase_rate * (bases[1] @ fit)
    inertia = model.inertia
    orbit_moment = omega_dot @ inertia.T + np.cross(omega_fit, omega_fit @ inertia.T)
    x = np.zeros((samples, NUM_MOMENT_INPUTS))
    x[:, 12:15] = omega_fit
    correction = np.linalg.lstsq(bases[0], orbit_moment - model.moment_map.moment(phases, x), rcond=None)[0]
    coefficients = model.moment_map.coefficients.copy()
    coefficients[:, :, 0] += correction
    anchored = dataclasses.replace(model, moment_map=MomentMap(coefficients, model.moment_map.splines))

    def rms(values) -> list[float]:
        return np.sqrt(np.mean(np.square(values), axis=0)).tolist()

    return anchored, {"samples": samples, "rms_angular_velocity_rad_s": rms(omega),
                      "rms_angular_velocity_fit_residual_rad_s": rms(omega - omega_fit),
                      "rms_orbit_moment_Nm": rms(orbit_moment), "rms_correction_Nm": rms(bases[0] @ correction)}


FLIGHT_VALIDATION_POINT = np.array([0.0, 0.0, -0.5e-3, 0.5e-3, 0.0, 0.0, 0.3, 0.0, 0.0])
"""A deviation from the periodic flight at a cycle's start at which the deviation model's one-cycle
prediction is checked against the free robot (:func:`flight_validation_error`): [d (6), m: the left L5b
0.5 mm shorter and the right L3b 0.5 mm longer, held (inside the strokes of the free flight, whose L5b
sits 0.2 mm below its maximum); δω_B (3), rad/s: a roll rate of 0.3 rad/s]."""


def flight_validation_error(model: PredictionModel, scenario, fly_cycle, samples: int = 240,
                            deviation=FLIGHT_VALIDATION_POINT) -> dict:
    """The deviation model's one-cycle prediction against the free robot's own flight.

    `fly_cycle(scenario, samples, lengths)` returns the full model's history x*(φ) over one cycle of a
    scenario (flight.periodic_orbit's form; diagram.fly_periodic_orbit flies it). The full model (plant,
    aerodynamics, servos: the scenario's robot, no controller) flies one cycle from
    the scenario's trimmed start (a periodic flight, at the model's L_nom) twice: as it is, and with
    `deviation` [d (6), m; δω_B (3), rad/s] applied at the start (the regulators set to and held at
    L_nom + d, the body's angular velocity changed by δω_B). The prediction model integrates F over the same
    cycle from the same two starts (Ω held, its air velocity at v_B0: no deviation of it is known at the
    start), with the crank at the generator's constant frequency. The error is that of the predicted
    deviation, (prediction with − without) − (full model with − without), over the cycle's `samples`.

    Returns per tracked quantity [roll, pitch, ωx, ωy, ωz] the RMS of the full model's deviation, the RMS
    error of the predicted deviation and their ratio, the errors at the cycle's end, and the prediction's
    RMS error on the unperturbed flight (what the anchoring to the orbit leaves).
    """
    from pydrake.math import RollPitchYaw
    from scipy.integrate import solve_ivp

    deviation = np.asarray(deviation, dtype=float)
    lengths = model.lengths_nominal + deviation[:6]
    orbit = fly_cycle(scenario, samples, model.lengths_nominal)
    initial = scenario.initial
    R_WB = RollPitchYaw(initial.roll_pitch_yaw).ToRotationMatrix().matrix()
    moved = dataclasses.replace(scenario, initial=dataclasses.replace(
        initial, regulator_lengths=[float(v) for v in lengths],
        angular_velocity=[float(v) for v in np.asarray(initial.angular_velocity) + R_WB @ deviation[6:9]]))
    flown = fly_cycle(moved, samples, lengths)
    period = 1.0 / scenario.generator.frequency
    times = period * np.arange(samples + 1) / samples

    def predict(start, command) -> np.ndarray:
        y0 = np.concatenate([command, np.zeros(6), start[:2], start[2:5]])

        def rhs(t, y):
            return model.derivatives(y[None], command[None], [model.crank_angle_initial + model.phase_rate * t])[0]

        solution = solve_ivp(rhs, (0.0, period), y0, t_eval=times, rtol=1e-9, atol=1e-12, method="DOP853")
        return solution.y.T[:, [12, 13, 14, 15, 16]]

    base, change = predict(orbit[0], model.lengths_nominal), predict(flown[0], lengths)
    full_change = flown[:, :5] - orbit[:, :5]
    error = (change - base) - full_change

    def rms(values) -> np.ndarray:
        return np.sqrt(np.mean(np.square(values), axis=0))

    return {"deviation": deviation.tolist(), "quantities": ["roll", "pitch", "wx_B", "wy_B", "wz_B"],
            "rms_full_deviation": rms(full_change).tolist(), "rms_error": rms(error).tolist(),
            "relative_rms_error": (rms(error) / np.maximum(rms(full_change), 1e-300)).tolist(),
            "end_full_deviation": full_change[-1].tolist(), "end_error": error[-1].tolist(),
            "rms_error_on_the_orbit": rms(base - orbit[:, :5]).tolist()}
