"""The robot's sensors (imu.py): noise statistics against their configured densities, the probe's lag against
its closed form, Drake's IMU on the plant against gravity at rest, the wiring of a flight on sensors (no
true state reaches the controller), a short closed loop on sensors, and the sensing section's validation."""

import math

import numpy as np
import pytest
import scipy.stats
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from aerobat_drake.config import ConfigError
from aerobat_drake.diagram import build_diagram, simulate
from aerobat_drake.outputs.metrics import run_metrics
from aerobat_drake.robot.plant import PlantConfig, add_aerobat
from aerobat_drake.scenario import Scenario, load_scenario
from aerobat_drake.sensing.imu import AirspeedConfig, AirspeedSensor, ImuConfig, ImuSampler, add_imu

IMU_SCENARIO = "scenarios/banking_turn_imu.yaml"


def sample(system, inputs, outputs, duration: float, period: float) -> list[np.ndarray]:
    """The held samples of `system`'s `outputs`, taken every `period` from t = 0 (a logger at t reads the
    sample taken one period before: the logs from t = period on); its inputs from the sources in `inputs`
    (port name: a constant vector, or a system whose output port feeds it)."""
    builder = DiagramBuilder()
    builder.AddSystem(system)
    for port, value in inputs.items():
        source = value if hasattr(value, "get_output_port") else ConstantVectorSource(np.asarray(value, dtype=float))
        builder.AddSystem(source)
        builder.Connect(source.get_output_port(), system.GetInputPort(port))
    logs = [LogVectorOutput(system.GetOutputPort(name), builder, period) for name in outputs]
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(duration)
    return [log.FindLog(simulator.get_context()).data()[:, 1:] for log in logs]


def test_imu_noise_and_constant_bias_have_their_configured_statistics():
    # The readings of a body at rest (ω = 0, f = 0) are b_const + σ·ν with σ = N·√rate: over 4000 samples the
    # sample mean lies within 4 standard errors of the seeded constant bias, and the sample variance inside
    # the chi-square band that holds the true variance with probability 1 − 1e-4.
    imu = ImuConfig(enabled=True, gyro_bias_random_walk=0.0, accel_bias_random_walk=0.0)
    sampler = ImuSampler(imu, seed=7)
    n = 4000
    readings = np.vstack([log[:, :n] for log in sample(sampler, {"angular_velocity": np.zeros(3), "specific_force": np.zeros(3)},
                                                      ("gyro", "accel"), n * imu.period, imu.period)])
    std = np.repeat([imu.gyro_noise_density, imu.accel_noise_density], 3) * math.sqrt(imu.rate)
    assert readings.shape == (6, n)
    np.testing.assert_array_less(np.abs(readings.mean(axis=1) - sampler.constant_bias), 4 * std / math.sqrt(n))
    low, high = scipy.stats.chi2.ppf([5e-5, 1 - 5e-5], n - 1) / (n - 1)
    ratio = readings.var(axis=1, ddof=1) / std**2
    assert np.all((ratio > low) & (ratio < high)), ratio
    # The constant bias is the seed's: the same for the same seed, another for another, of the configured size.
    assert np.array_equal(ImuSampler(imu, seed=7).constant_bias, sampler.constant_bias)
    assert not np.allclose(ImuSampler(imu, seed=8).constant_bias, sampler.constant_bias)


def test_imu_bias_random_walk_grows_as_its_density_says():
    # b_rw,n = Σ K √period μ: its variance after time t is K² t. Over 40 seeds at t = 2 s the sample variance
    # of the walk lies inside the chi-square band (39 degrees of freedom, probability 1 − 1e-3).
    imu = ImuConfig(enabled=True, gyro_noise_density=0.0, gyro_bias_std=0.0, accel_noise_density=0.0,
                    accel_bias_std=0.0, gyro_bias_random_walk=1e-3, accel_bias_random_walk=1e-2)
    ends = np.array([sample(ImuSampler(imu, seed), {"angular_velocity": np.zeros(3), "specific_force": np.zeros(3)},
                            ("bias",), 2.0, 2.0)[0][:, -1] for seed in range(40)])
    expected = np.repeat([1e-3, 1e-2], 3)**2 * 2.0
    low, high = scipy.stats.chi2.ppf([5e-4, 1 - 5e-4], 39) / 39
    ratio = (ends**2).mean(axis=0) / expected  # the walk's mean is zero
    assert np.all((ratio > low * 39 / 40) & (ratio < high * 40 / 39)), ratio


def test_airspeed_probe_lags_as_a_first_order_system():
    # The probe's lag starts at its first input, v(0) = 0 here; the air velocity then steps to v (between the
    # samples at 0 and 1 ms) and is held, so that the reading at t_n = n·1 ms is v (1 − exp(−t_n/τ)), the first-
    # order lag's closed form, exact at the samples for an input held between them.
    config = AirspeedConfig(enabled=True, noise_std=0.0, time_constant=0.02)
    v = np.array([2.0, -0.1, 0.3])
    step = TrajectorySource(PiecewisePolynomial.ZeroOrderHold([0.0, 5e-4, 1.0], np.column_stack([np.zeros(3), v, v])))
    readings, = sample(AirspeedSensor(config, 1e-3, seed=0), {"air_velocity_B": step}, ("air_velocity_B",), 0.08, 1e-3)
    times = 1e-3 * np.arange(readings.shape[1])
    np.testing.assert_allclose(readings, np.outer(v, 1 - np.exp(-times / 0.02)), rtol=1e-12, atol=1e-15)


def test_drakes_imu_on_the_resting_robot_reads_gravity():
    # The body welded to the world with the wings still: the gyroscope reads 0 and the accelerometer the
    # specific force −g = +9.81 m/s² along z_B (up), the closed form at rest; both at the IMU's samples.
    builder = DiagramBuilder()
    aerobat = add_aerobat(builder, PlantConfig(mount="welded"))
    imu = add_imu(builder, aerobat, ImuConfig(enabled=True, gyro_noise_density=0.0, gyro_bias_std=0.0,
                                              gyro_bias_random_walk=0.0, accel_noise_density=0.0, accel_bias_std=0.0,
                                              accel_bias_random_walk=0.0), seed=0)
    desired = builder.AddSystem(ConstantVectorSource(np.zeros(aerobat.plant.get_desired_state_input_port(
        aerobat.model_instance).size())))
    builder.Connect(desired.get_output_port(), aerobat.plant.get_desired_state_input_port(aerobat.model_instance))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = aerobat.plant.GetMyMutableContextFromRoot(context)
    aerobat.plant.SetVelocities(plant_context, np.zeros(aerobat.plant.num_velocities()))
    simulator.AdvanceTo(2e-3)
    imu_context = imu.GetMyContextFromRoot(context)
    np.testing.assert_allclose(imu.GetOutputPort("gyro").Eval(imu_context), np.zeros(3), atol=1e-9)
    gravity = -aerobat.plant.gravity_field().gravity_vector()
    np.testing.assert_allclose(imu.GetOutputPort("accel").Eval(imu_context), gravity, atol=1e-6)


def upstream(diagram, system, port_name: str) -> set[str]:
    """The names of every system that feeds `system`'s input `port_name`, directly or through others."""
    connections = diagram.connection_map()
    seen, frontier = set(), [(system, system.GetInputPort(port_name).get_index())]
    while frontier:
        sink, index = frontier.pop()
        source = connections.get((sink, index))
        if source is None or source[0].get_name() in seen:
            continue
        feeder = source[0]
        seen.add(feeder.get_name())
        frontier += [(feeder, feeder.get_input_port(i).get_index()) for i in range(feeder.num_input_ports())]
    return seen


def test_on_sensors_no_true_state_reaches_the_controller():
    # The cycle MPC's body state and air velocity come from the cycle filter alone, which reads the inertial
    # filter and the regulators' own position sensors; upstream of them the plant appears only behind the
    # IMU's and the probe's samplers (and the body sensor only behind the probe: the true air velocity it
    # measures). Without sensing, the controller reads the body sensor (the true state) directly.
    handles = build_diagram(load_scenario(IMU_SCENARIO))
    diagram, controller = handles.diagram, handles.controller
    connections = diagram.connection_map()
    for name in ("body_state", "air_velocity_B"):
        source = connections[(controller, controller.GetInputPort(name).get_index())]
        assert (source[0].get_name(), source[0].get_output_port(source[1]).get_name()) == ("cycle_state_estimator", name)
    estimator = diagram.GetSubsystemByName("inertial_estimator")
    direct = {port: connections[(estimator, estimator.GetInputPort(port).get_index())][0].get_name()
              for port in ("gyro", "accel", "airspeed")}
    assert direct == {"gyro": "imu", "accel": "imu", "airspeed": "airspeed_sensor"}
    cycle = diagram.GetSubsystemByName("cycle_state_estimator")
    assert {connections[(cycle, cycle.get_input_port(i).get_index())][0].get_name()
            for i in range(cycle.num_input_ports())} == {
        "inertial_estimator", handles.regulators.get_name()}
    # Every system between the plant and the controller's body state is a sensor, its sampler or the estimator.
    feeders = upstream(diagram, controller, "body_state")
    assert {"imu", "airspeed_sensor", "inertial_estimator", "gyroscope", "accelerometer", "body_sensor"} <= feeders
    sensor = diagram.GetSubsystemByName("body_sensor")
    readers = [sink.get_name() for (sink, _), (source, _) in connections.items() if source is sensor]
    assert sorted(readers) == ["airspeed_sensor", "true_air_velocity_B_logger", "true_body_state_logger"]
    baseline = build_diagram(Scenario())
    source = baseline.diagram.connection_map()[(baseline.controller, baseline.controller.GetInputPort("body_state").get_index())]
    assert source[0].get_name() == "body_sensor"


def test_default_scenario_has_no_sensors():
    handles = build_diagram(Scenario())
    names = {system.get_name() for system in handles.diagram.GetSystems()}
    assert not names & {"imu", "gyroscope", "accelerometer", "airspeed_sensor", "inertial_estimator",
                        "cycle_state_estimator", "position_fix"}
    assert "estimator_estimate" not in handles.loggers


@pytest.mark.parametrize("data, field", [
    ("sensing: {imu: {enabled: true}}", "scenario.sensing.imu.enabled needs scenario.sensing.airspeed.enabled"),
    ("sensing: {airspeed: {enabled: true}}", "scenario.sensing.airspeed.enabled"),
    ("sensing: {imu: {gyro_noise_density: -1.0}}", "scenario.sensing.imu.gyro_noise_density"),
    ("sensing: {imu: {rate: 0.0}}", "scenario.sensing.imu.rate"),
    ("sensing: {airspeed: {time_constant: 0.0}}", "scenario.sensing.airspeed.time_constant"),
    ("sensing: {position_fix: {noise_std: -1.0}}", "scenario.sensing.position_fix.noise_std"),
    ("sensing: {seed: -3}", "scenario.sensing.seed"),
    ("sensing: {estimator: {cycle_fit_window: 0.0}}", "scenario.sensing.estimator.cycle_fit_window"),
    ("sensing: {estimator: {initial_attitude_std: [0.1, 0.1]}}", "scenario.sensing.estimator.initial_attitude_std"),
    ("sensing: {imu: {enabled: true, rate: 3000.0}, airspeed: {enabled: true}}", "scenario.sensing.imu.rate"),
    ("{control: false, sensing: {imu: {enabled: true}, airspeed: {enabled: true}}}", "scenario.sensing.imu.enabled"),
    ("{sensor_noise: {attitude_std: 0.01}, sensing: {imu: {enabled: true}, airspeed: {enabled: true}}}",
     "scenario.sensor_noise"),
    ("sensing: {imu: {gyro_bias: 1.0}}", "scenario.sensing.imu.gyro_bias"),
])
def test_sensing_validation_names_the_field(data, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        load_scenario(data=data)


@pytest.fixture(scope="module")
def short_flight_on_sensors():
    """0.4 s of the banking turn on sensors (the datasheet's noise and biases, seed 0): handles and metrics."""
    scenario = load_scenario(IMU_SCENARIO)
    scenario.duration = 0.4
    handles = build_diagram(scenario)
    result = simulate(handles)
    logs, metrics = run_metrics(handles, result)
    return handles, logs, metrics


def test_short_flight_on_sensors_reports_the_estimators_errors(short_flight_on_sensors):
    # The metrics of a flight on sensors carry the estimator's errors, and its roll and pitch errors are what
    # its covariance allows: inside 3 of its reported standard deviations at 99 % of the logged estimates (the
    # errors of a consistent filter exceed 3σ at 0.3 % of the times per axis; we allow 1 %, the times being
    # correlated). (Its rates are checked against a closed form in test_estimator.py.)
    _, logs, metrics = short_flight_on_sensors
    estimation = metrics["estimation"]
    assert estimation["cycle_start"]["cycles"] == 4  # the starts at 0.1, 0.2, 0.3 s and the last log, 0.4 s
    for name in ("attitude_rms_error_deg", "rate_rms_error_deg_s", "air_velocity_rms_error_m_s"):
        assert math.isfinite(estimation[name]) and math.isfinite(estimation["cycle_start"].get(
            name.replace("air_velocity", "velocity"), 0.0))
    estimate = logs["estimator_estimate"].data()
    known = estimate[-1] >= 0
    truth = logs["true_body_state"]
    true_rp = np.array([np.interp(estimate[-1, known], truth.sample_times(), truth.data()[k]) for k in range(2)])
    std = np.sqrt(logs["estimator_attitude_covariance"].data()[[0, 4]][:, known])
    assert np.mean(np.abs(estimate[:2, known] - true_rp) <= 3 * std) >= 0.99
