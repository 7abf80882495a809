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


def controller_solve_times(ticks: int = 100, dircol_every: int = 5, model_file=None) -> dict:
    """Collocation-controller solve times on one sequence of problems (ms): p50, p95, p99, max and the
    mean evaluation count for the hand-built program with SNOPT (the closed loop that makes the
    sequence: a 15° roll step at 0.05 s on the identified prediction model, 200 Hz, warm-started from
    the shifted previous solution), the same problems with IPOPT, and Drake's DirectCollocation with
    SNOPT on every `dircol_every`-th problem (same initial guesses), and each one's failures."""
    import math

    import numpy as np
    from scipy.integrate import solve_ivp

    from aerobat_drake.controller import CollocationProgram, CollocationSolution, ControllerConfig, solve_direct_collocation
    from aerobat_drake.prediction import DEFAULT_MODEL_FILE, NUM_REGULATORS, NUM_STATES, PredictionModel

    model = PredictionModel.load(model_file or DEFAULT_MODEL_FILE)
    config = ControllerConfig()
    n = config.knots
    snopt = CollocationProgram(model, config, "snopt")
    y = np.concatenate([model.lengths_nominal, np.zeros(6), [0.0, math.radians(-10.0)], np.zeros(3)])
    phase = model.crank_angle_initial
    command, previous, previous_phase = model.lengths_nominal.copy(), None, None
    problems, snopt_times, snopt_evals, failures = [], [], [], 0
    for k in range(ticks):
        t = k * config.period
        reference = np.radians([15.0 if t >= 0.05 else 0.0, -10.0])
        guess = (snopt.constant_guess(y) if previous is None
                 else snopt.shifted_guess(previous, config.period, y, previous_phase))
        problems.append((y.copy(), phase, reference, guess))
        solution = snopt.solve(y, phase, reference, guess=guess)
        snopt_times.append(solution.wall_time)
        snopt_evals.append(solution.evaluations)
        if solution.success:
            command, previous, previous_phase = solution.commands[0], solution.decision_vector, phase
        else:
            failures += 1

        def rhs(_, s, u=command):
            return np.append(model.derivatives(s[None, :NUM_STATES], u[None], [s[NUM_STATES]])[0], model.phase_rate)

        end = solve_ivp(rhs, (0.0, config.period), np.append(y, phase), rtol=1e-8, atol=1e-10).y[:, -1]
        y, phase = end[:NUM_STATES], end[NUM_STATES]

    ipopt = CollocationProgram(model, config, "ipopt")
    ipopt_times, ipopt_evals, ipopt_failures = [], [], 0
    for y0, phase0, reference, guess in problems:
        solution = ipopt.solve(y0, phase0, reference, guess=guess)
        ipopt_times.append(solution.wall_time)
        ipopt_evals.append(solution.evaluations)
        ipopt_failures += not solution.success
    dircol_times, dircol_failures = [], 0
    for y0, phase0, reference, guess in problems[::dircol_every]:
        states = guess[:NUM_STATES * n].reshape(n, NUM_STATES)
        commands = guess[NUM_STATES * n:(NUM_STATES + NUM_REGULATORS) * n].reshape(n, NUM_REGULATORS)
        start = CollocationSolution(states, commands, float(guess[-1]), True, 0, 0.0, 0.0, 0, "guess")
        solution = solve_direct_collocation(model, config, y0, phase0, reference, guess=start)
        dircol_times.append(solution.wall_time)
        dircol_failures += not solution.success

    def summary(prefix, times, evals=None):
        ms = 1e3 * np.asarray(times)
        out = {f"{prefix}_p50_ms": float(np.percentile(ms, 50)), f"{prefix}_p95_ms": float(np.percentile(ms, 95)),
               f"{prefix}_p99_ms": float(np.percentile(ms, 99)), f"{prefix}_max_ms": float(ms.max()),
               f"{prefix}_solves": len(ms)}
        if evals is not None:
            out[f"{prefix}_mean_evaluations"] = float(np.mean(evals))
        return out

    result = {"controller_final_roll_deg": float(np.degrees(y[12])), "snopt_failures": failures,
              "ipopt_failures": ipopt_failures, "dircol_failures": dircol_failures}
    result.update(summary("snopt", snopt_times, snopt_evals))
    result.update(summary("ipopt", ipopt_times, ipopt_evals))
    result.update(summary("dircol", dircol_times))
    return result
