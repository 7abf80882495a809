"""Disturbances and faults against independent references: the 1-cosine gust's closed form, the Dryden
filters' analytic spectra and variances, a stuck regulator that stays put in closed loop while the
controller commands it, seeded sensor noise, and model error that changes the plant and not the
controller's model."""

import dataclasses
import math

import numpy as np
import pytest
import scipy.signal
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from aerobat_drake.aero.wind import DisturbanceConfig, GustConfig, TurbulenceConfig, WindSource, dryden_turbulence
from aerobat_drake.diagram import build_diagram, set_initial_state, simulate
from aerobat_drake.flight.flap_cycle_model import DEFAULT_FLAP_CYCLE_MODEL_FILE, FlapCycleModel
from aerobat_drake.outputs.metrics import run_metrics
from aerobat_drake.robot.plant import REGULATOR_NAMES
from aerobat_drake.scenario import ModelErrorConfig, Scenario, load_scenario
from aerobat_drake.sensing.body_sensor import SensorNoise, SensorNoiseConfig


def sampled_output(system, period, samples):
    """The system's output at t = 0, period, …: the simulator advanced to each sample time."""
    simulator = Simulator(system)
    context = simulator.get_mutable_context()
    values = []
    for n in range(samples):
        simulator.AdvanceTo(n * period)
        values.append(system.get_output_port().Eval(system.GetMyContextFromRoot(context)).copy())
    return np.array(values)


# ----- the 1-cosine gust
def test_the_wind_source_blows_the_one_minus_cosine_gust_on_the_constant_wind():
    """v(t) = (A/2)(1 − cos(2π(t − t0)/T)) along the unit direction for t0 ≤ t ≤ t0 + T, zero outside."""
    A, t0, T, h = 0.8, 0.1, 0.2, 1e-3
    wind = np.array([1.0, 0.0, -0.5])
    source = WindSource(wind, DisturbanceConfig(gust=GustConfig(amplitude=A, direction=[0.0, 3.0, 4.0], start=t0,
                                                                duration=T)), h, 0.4)
    output = sampled_output(source, h, 400)
    t = h * np.arange(400)
    inside = (t >= t0) & (t <= t0 + T)
    closed_form = np.where(inside, 0.5 * A * (1 - np.cos(2 * np.pi * (t - t0) / T)), 0.0)
    np.testing.assert_allclose(output, wind + closed_form[:, None] * np.array([0.0, 0.6, 0.8]), atol=1e-12)
    np.testing.assert_array_equal(output[~inside], np.tile(wind, (np.count_nonzero(~inside), 1)))
    mid = round((t0 + T / 2) / h)
    assert np.linalg.norm(output[mid] - wind) == pytest.approx(A, abs=1e-12)  # the peak, at mid-gust
    # Continuous: no step larger than the closed form's steepest slope, πA/T, times the sample period.
    assert np.max(np.linalg.norm(np.diff(output, axis=0), axis=1)) <= math.pi * A / T * h * (1 + 1e-9)


def test_with_a_gust_the_aerodynamics_and_the_sensor_read_the_wind_source():
    """Without a disturbance the wind stays the diagram's fixed input; with one, a wind source feeds the
    aerodynamics and the body sensor's air velocity (which includes the gust, as an airspeed sensor's)."""
    plain = build_diagram(Scenario(duration=0.1))
    assert plain.diagram.HasInputPort("wind_velocity_W") and not plain.diagram.HasOutputPort("wind_velocity_W")
    turbulence = dataclasses.replace(Scenario().disturbances.turbulence, intensities=[0.5, 0.5, 0.5])
    scenario = Scenario(duration=0.1, wind=[0.3, -0.2, 0.1], disturbances=DisturbanceConfig(turbulence=turbulence))
    handles = build_diagram(scenario)
    assert not handles.diagram.HasInputPort("wind_velocity_W")
    context = handles.diagram.CreateDefaultContext()
    set_initial_state(handles, context)
    wind_W = handles.diagram.GetOutputPort("wind_velocity_W").Eval(context)
    np.testing.assert_allclose(wind_W, scenario.wind + dryden_turbulence(scenario.disturbances.turbulence, 1e-4, 1)[0])
    aero_context = handles.aero.GetMyContextFromRoot(context)
    np.testing.assert_array_equal(handles.aero.get_wind_velocity_input_port().Eval(aero_context), wind_W)
    sensor = handles.diagram.GetSubsystemByName("body_sensor")
    plant_context = handles.aerobat.plant.GetMyContextFromRoot(context)
    X_WB = handles.aerobat.plant.EvalBodyPoseInWorld(plant_context, handles.aerobat.body)
    v_WB = handles.aerobat.plant.EvalBodySpatialVelocityInWorld(plant_context, handles.aerobat.body).translational()
    np.testing.assert_allclose(sensor.GetOutputPort("air_velocity_B").Eval(sensor.GetMyContextFromRoot(context)),
                               X_WB.rotation().inverse() @ (v_WB - wind_W), atol=1e-12)


# ----- Dryden turbulence
V = 2.0
TURBULENCE = TurbulenceConfig(intensities=[1.0, 0.6, 0.3], scale_lengths=[4.0, 4.0, 1.5], airspeed=V, seed=3)


def analytic_psd(omega, sigma, L, longitudinal):
    """MIL-HDBK-1797's one-sided Dryden spectra, per rad/s (∫₀^∞ Φ dω = σ²)."""
    x = L * omega / V
    if longitudinal:
        return sigma**2 * 2 * L / (math.pi * V) / (1 + x**2)
    return sigma**2 * L / (math.pi * V) * (1 + 3 * x**2) / (1 + x**2)**2


def test_the_dryden_filters_have_the_analytic_spectra_and_variances():
    h = 0.01
    turbulence = dryden_turbulence(TURBULENCE, h, 2**21)  # 5.8 h of flight
    frequency, psd_hz = scipy.signal.welch(turbulence, fs=1 / h, nperseg=2**14, axis=0)
    omega, psd = 2 * np.pi * frequency, psd_hz / (2 * np.pi)  # one-sided per Hz → per rad/s
    for k, (sigma, L) in enumerate(zip(TURBULENCE.intensities, TURBULENCE.scale_lengths)):
        assert turbulence[:, k].var() == pytest.approx(sigma**2, rel=0.05)
        edges = np.geomspace(0.5, 20.0, 7) * V / L  # log bands around the corner V/L
        for low, high in zip(edges[:-1], edges[1:]):
            band = (omega >= low) & (omega < high)
            assert np.count_nonzero(band) >= 3
            ratio = psd[band, k].mean() / analytic_psd(omega[band], sigma, L, k == 0).mean()
            assert ratio == pytest.approx(1.0, abs=0.12), (k, low, high)


def test_the_turbulence_is_stationary_from_the_start_and_a_function_of_its_seed_alone():
    config = TurbulenceConfig(intensities=[1.0, 0.6, 0.3], scale_lengths=[23.0, 23.0, 3.05], airspeed=V)
    # Over 200 seeds the first sample has the stationary σ (from rest it would be zero).
    first = np.array([dryden_turbulence(TurbulenceConfig(**{**vars(config), "seed": seed}), 1e-4, 1)[0]
                      for seed in range(200)])
    np.testing.assert_allclose(first.std(axis=0), config.intensities, rtol=0.15)
    np.testing.assert_array_equal(dryden_turbulence(config, 1e-4, 500), dryden_turbulence(config, 1e-4, 900)[:500])
    assert not np.allclose(dryden_turbulence(config, 1e-4, 500),
                           dryden_turbulence(TurbulenceConfig(**{**vars(config), "seed": 1}), 1e-4, 500))


# ----- a stuck regulator
def test_a_stuck_regulator_stays_put_while_the_controller_commands_it():
    """Left L5a sticks at 0.05 s in a closed loop asked for a 15° bank at once: the cycle MPC's commands for
    it keep moving, its plant joint does not (within SAP's compliance), and its neighbour still follows."""
    stuck_time = 0.05
    scenario = load_scenario(data=f"""
duration: 0.35
reference: {{roll_steps: [[0.0, {math.radians(15.0)}]]}}
regulator_faults: {{stuck_regulator: left_l5a, stuck_time: {stuck_time}, stuck_mode: hold}}
""")
    handles = build_diagram(scenario)
    logs, _ = run_metrics(handles, simulate(handles))
    stuck, neighbour = REGULATOR_NAMES.index("left_l5a"), REGULATOR_NAMES.index("left_l5b")
    t_command, commands = logs["regulator_command"].sample_times(), logs["regulator_command"].data()
    t, plant_state = logs["plant_state"].sample_times(), logs["plant_state"].data()
    lengths = plant_state[handles.aerobat.position_indices(list(REGULATOR_NAMES))]
    after = t >= stuck_time
    assert np.ptp(commands[stuck, t_command >= stuck_time]) > 1e-4  # m: commanded to move
    assert np.max(np.abs(lengths[stuck, after] - lengths[stuck, np.argmax(after)])) < 2e-6  # m: it does not
    assert np.ptp(lengths[neighbour, after]) > 1e-4


# ----- sensor noise
def test_sensor_noise_is_seeded_gaussian_noise_plus_bias_held_per_sample():
    config = SensorNoiseConfig(attitude_std=0.02, rate_std=0.3, attitude_bias=[0.01, -0.02, 0.0],
                               rate_bias=[0.0, 0.5, -0.1], seed=7)
    measured = np.array([0.1, -0.2, 0.3, 1.0, -2.0, 0.5])
    period, samples = 0.01, 4000

    def noisy(config):
        builder = DiagramBuilder()
        source = builder.AddSystem(ConstantVectorSource(measured))
        noise = builder.AddSystem(SensorNoise(config, period))
        builder.Connect(source.get_output_port(), noise.get_input_port())
        builder.ExportOutput(noise.get_output_port())
        return sampled_output(builder.Build(), period, samples)

    error = noisy(config) - measured
    std = np.repeat([config.attitude_std, config.rate_std], 3)
    np.testing.assert_allclose(error.mean(axis=0), config.attitude_bias + config.rate_bias, atol=4 * std.max() / 63)
    np.testing.assert_allclose(error.std(axis=0), std, rtol=0.05)
    assert abs(np.corrcoef(error[1:, 0], error[:-1, 0])[0, 1]) < 0.06  # white from sample to sample
    np.testing.assert_array_equal(noisy(config), noisy(config))
    assert not np.allclose(noisy(SensorNoiseConfig(**{**vars(config), "seed": 8})), noisy(config))


def test_sensor_bias_reaches_the_controller_and_not_the_sensor():
    scenario = Scenario(duration=0.1, sensor_noise=SensorNoiseConfig(attitude_bias=[0.05, -0.03, 0.0],
                                                                     rate_bias=[0.2, 0.0, 0.0]))
    handles = build_diagram(scenario)
    context = handles.diagram.CreateDefaultContext()
    set_initial_state(handles, context)
    sensor = handles.diagram.GetSubsystemByName("body_sensor")
    true_state = sensor.GetOutputPort("body_state").Eval(sensor.GetMyContextFromRoot(context))
    seen = handles.controller.body_state_input.Eval(handles.controller.GetMyContextFromRoot(context))
    np.testing.assert_allclose(seen - true_state, [0.05, -0.03, 0.0, 0.2, 0.0, 0.0], atol=1e-15)


# ----- model error
def test_model_error_changes_the_plant_and_not_the_controllers_model():
    error = ModelErrorConfig(body_mass_offset=2e-3, center_of_mass_offset=[0.003, 0.0, -0.002],
                             inertia_scale=[1.2, 1.0, 0.9], air_density_offset=-0.2)
    nominal, handles = build_diagram(Scenario(duration=0.1)), build_diagram(Scenario(duration=0.1, model_error=error))
    bodies = [h.aerobat.plant.GetBodyByName("body", h.aerobat.model_instance) for h in (nominal, handles)]
    inertias = [body.default_spatial_inertia() for body in bodies]
    assert inertias[1].get_mass() == pytest.approx(inertias[0].get_mass() + 2e-3, rel=1e-9)
    np.testing.assert_allclose(inertias[1].get_com(), [0.003, 0.0, -0.002], atol=1e-12)
    np.testing.assert_allclose(inertias[0].get_com(), 0.0, atol=1e-15)
    about_com = [M.Shift(M.get_com()).CalcRotationalInertia().CopyToFullMatrix3() for M in inertias]
    np.testing.assert_allclose(np.diag(about_com[1]), np.diag(about_com[0]) * [1.2, 1.0, 0.9], rtol=1e-6)
    assert handles.aero.config.air_density == pytest.approx(nominal.aero.config.air_density - 0.2)
    shipped = FlapCycleModel.load(DEFAULT_FLAP_CYCLE_MODEL_FILE)
    for controller in (nominal.controller, handles.controller):
        np.testing.assert_array_equal(controller.model.augmented[0], shipped.augmented[0])
        np.testing.assert_array_equal(controller.model.augmented[1], shipped.augmented[1])
