"""Measurement routines behind scripts/benchmark.py; each returns a dict of numbers."""

import statistics
import time
import tracemalloc


def wake_frame_cost(grid_points: int = 100, repeats: int = 5, frequency: float = 10.0,
                    sample_rate: float = 1000.0) -> dict:
    """One wake vorticity frame on a grid_points² frontal grid with a one-cycle wake (16 strips, the
    synthetic flapping history sampled at sample_rate): wall time (median of `repeats`, ms) and peak
    traced memory (MB), with the default ring cutoff and without it."""
    from aerobat_drake.wake import WakeConfig, synthetic_flapping_history, vorticity_frame

    history = synthetic_flapping_history(frequency=frequency, sample_rate=sample_rate, cycles=1.0)
    k = len(history.t) - 1
    result = {"wake_samples": len(history.t), "wake_grid_points": grid_points**2}
    for label, config in (("", WakeConfig(grid_points=grid_points)),
                          ("_no_cutoff", WakeConfig(grid_points=grid_points, cutoff_core_radii=1e9))):
        frame = vorticity_frame(history, k, config)  # warm-up
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            vorticity_frame(history, k, config)
            times.append(time.perf_counter() - start)
        tracemalloc.start()
        vorticity_frame(history, k, config)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        result[f"wake_frame_ms{label}"] = 1e3 * statistics.median(times)
        result[f"wake_frame_peak_mb{label}"] = peak / 2**20
        result[f"wake_segments{label}"] = frame.segments
    return result


def flapping_aerobat(with_aero: bool, free_floating: bool = True):
    """Simulator of the full plant flapping at 10 Hz (generator → crank servos, regulators held at
    nominal), with or without the aerodynamics connected through the plant's ports; the body free and
    moving forward at 2 m/s, or welded; fixed-step RK3 at the plant's step. Returns (simulator, aerobat,
    aero or None)."""
    import math

    import numpy as np
    from pydrake.math import RigidTransform
    from pydrake.multibody.math import SpatialVelocity
    from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource, MatrixGain, Multiplexer

    from aerobat_drake.aero import add_indicial_aero
    from aerobat_drake.generator import Generator
    from aerobat_drake.kinematics import NOMINAL_REGULATOR_LENGTHS
    from aerobat_drake.plant import PlantConfig, add_aerobat

    builder = DiagramBuilder()
    aerobat = add_aerobat(builder, PlantConfig(free_floating=free_floating))
    generator = builder.AddSystem(Generator())
    lengths = np.tile(NOMINAL_REGULATOR_LENGTHS, 2)
    held = builder.AddSystem(ConstantVectorSource(np.concatenate([lengths, np.zeros(6)])))
    mux = builder.AddSystem(Multiplexer([4, 12]))
    builder.Connect(generator.get_crank_desired_state_output_port(), mux.get_input_port(0))
    builder.Connect(held.get_output_port(), mux.get_input_port(1))
    gain = builder.AddSystem(MatrixGain(aerobat.desired_state_from_commands()))
    builder.Connect(mux.get_output_port(), gain.get_input_port())
    builder.Connect(gain.get_output_port(), aerobat.plant.get_desired_state_input_port(aerobat.model_instance))
    aero = add_indicial_aero(builder, aerobat.plant) if with_aero else None
    simulator = Simulator(builder.Build())
    plant_context = aerobat.plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    aerobat.set_posture(plant_context, -math.pi / 2, lengths, 2 * math.pi * 10.0)
    if free_floating:
        aerobat.set_body_state(plant_context, RigidTransform(), SpatialVelocity(np.zeros(3), [2.0, 0.0, 0.0]))
    ResetIntegratorFromFlags(simulator, "runge_kutta3", aerobat.plant.time_step())
    simulator.get_mutable_integrator().set_fixed_step_mode(True)
    return simulator, aerobat, aero


def aero_derivative_cost(repeats: int = 3000) -> dict:
    """Σ_Aero on the full plant (16 strips, 32 states): median wall time of one evaluation, µs.

    aero_derivative_us: derivatives after a change of ξ (strip kinematics cached, as within an
    integration step); aero_derivative_fresh_inputs_us: after a change of the plant state (the plant's
    body poses and velocities are recomputed and read, then the strip kinematics); aero_forces_us: the
    spatial-force output after a change of ξ; *_setup_us: the cost of the state change alone.
    """
    import numpy as np

    simulator, aerobat, aero = flapping_aerobat(with_aero=True)
    root = simulator.get_mutable_context()
    context = aero.GetMyMutableContextFromRoot(root)
    plant_context = aerobat.plant.GetMyMutableContextFromRoot(root)
    q = aerobat.plant.GetPositions(plant_context)
    states = np.random.default_rng(0).normal(scale=0.01, size=(64, aero.num_continuous_states()))
    derivatives = aero.AllocateTimeDerivatives()
    forces_port = aero.get_spatial_forces_output_port()
    k = [0]

    def new_state():
        k[0] = (k[0] + 1) % len(states)
        context.SetContinuousState(states[k[0]])

    def median_us(call) -> float:
        for _ in range(100):
            call()
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            call()
            times.append(time.perf_counter() - start)
        return 1e6 * statistics.median(times)

    return {
        "aero_strips": aero.strips.count,
        "aero_derivative_us": median_us(lambda: (new_state(), aero.CalcTimeDerivatives(context, derivatives))),
        "aero_derivative_setup_us": median_us(new_state),
        "aero_derivative_fresh_inputs_us": median_us(
            lambda: (aerobat.plant.SetPositions(plant_context, q), aero.CalcTimeDerivatives(context, derivatives))),
        "aero_derivative_fresh_inputs_setup_us": median_us(lambda: aerobat.plant.SetPositions(plant_context, q)),
        "aero_forces_us": median_us(lambda: (new_state(), forces_port.Eval(context))),
    }


def aero_simulation_overhead(duration: float = 0.2) -> dict:
    """Wall seconds per simulated second of the flapping full plant without and with Σ_Aero (fixed-step
    RK3 at the plant's 1e-4 s step, after 0.01 s of warm-up), and the difference."""
    result = {}
    for label, with_aero in (("without_aero", False), ("with_aero", True)):
        simulator, _, _ = flapping_aerobat(with_aero)
        simulator.AdvanceTo(0.01)
        start = time.perf_counter()
        simulator.AdvanceTo(0.01 + duration)
        result[f"flapping_wall_per_sim_s_{label}"] = (time.perf_counter() - start) / duration
    result["aero_added_wall_per_sim_s"] = (result["flapping_wall_per_sim_s_with_aero"]
                                           - result["flapping_wall_per_sim_s_without_aero"])
    return result
