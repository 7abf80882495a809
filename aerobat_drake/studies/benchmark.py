"""Measurement routines behind scripts/benchmark.py; each returns a dict of numbers."""

import statistics
import time
import tracemalloc


def wake_frame_cost(grid_points: int = 100, repeats: int = 5, frequency: float = 10.0,
                    sample_rate: float = 1000.0) -> dict:
    """One wake vorticity frame on a grid_points² frontal grid with a one-cycle wake (16 strips, the
    synthetic flapping history sampled at sample_rate): wall time (median of `repeats`, ms) and peak
    traced memory (MB), with the default ring cutoff and without it."""
    from aerobat_drake.aero.wake import WakeConfig, synthetic_flapping_history, vorticity_frame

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


def flapping_aerobat(with_aero: bool, free_floating: bool = True, aero_config=None):
    """Simulator of the full plant flapping at 10 Hz (generator → crank servos, regulators held at
    nominal), with or without the aerodynamics (`aero_config`, default AeroConfig()) connected through the
    plant's ports; the body free and moving forward at 2 m/s, or welded; Σ_Aero steps with the plant (its
    default), so nothing is left for the integrator (fixed-step RK3 at the plant's step, as in the
    scenarios). Returns (simulator, aerobat, aero or None)."""
    import math

    import numpy as np
    from pydrake.math import RigidTransform
    from pydrake.multibody.math import SpatialVelocity
    from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource, MatrixGain, Multiplexer

    from aerobat_drake.aero.indicial_aero import add_indicial_aero
    from aerobat_drake.robot.generator import Generator
    from aerobat_drake.robot.kinematics import NOMINAL_REGULATOR_LENGTHS
    from aerobat_drake.robot.plant import PlantConfig, add_aerobat

    builder = DiagramBuilder()
    aerobat = add_aerobat(builder, PlantConfig(mount="free" if free_floating else "welded"))
    generator = builder.AddSystem(Generator())
    lengths = np.tile(NOMINAL_REGULATOR_LENGTHS, 2)
    held = builder.AddSystem(ConstantVectorSource(np.concatenate([lengths, np.zeros(6)])))
    mux = builder.AddSystem(Multiplexer([4, 12]))
    builder.Connect(generator.get_crank_desired_state_output_port(), mux.get_input_port(0))
    builder.Connect(held.get_output_port(), mux.get_input_port(1))
    gain = builder.AddSystem(MatrixGain(aerobat.desired_state_from_commands()))
    builder.Connect(mux.get_output_port(), gain.get_input_port())
    builder.Connect(gain.get_output_port(), aerobat.plant.get_desired_state_input_port(aerobat.model_instance))
    aero = add_indicial_aero(builder, aerobat.plant, aero_config) if with_aero else None
    simulator = Simulator(builder.Build())
    plant_context = aerobat.plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    aerobat.set_posture(plant_context, -math.pi / 2, lengths, 2 * math.pi * 10.0)
    if free_floating:
        aerobat.set_body_state(plant_context, RigidTransform(), SpatialVelocity(np.zeros(3), [2.0, 0.0, 0.0]))
    ResetIntegratorFromFlags(simulator, "runge_kutta3", aerobat.plant.time_step())
    simulator.get_mutable_integrator().set_fixed_step_mode(True)
    return simulator, aerobat, aero


def aero_step_cost(repeats: int = 3000, aero_config=None) -> dict:
    """Σ_Aero on the full plant (16 strips, 32 lag states): median wall time of one evaluation of its forces
    after a change of the plant state (the strips' bodies' kinematics, the airflow, the Wagner equations,
    the loads: `spatial_forces_at`), in isolation (warm caches), µs; *_setup_us: the state change alone.
    (In a simulation Σ_Aero does this once per plant step, with one RK4 step of the lag states.)"""
    simulator, aerobat, aero = flapping_aerobat(with_aero=True, aero_config=aero_config)
    root = simulator.get_mutable_context()
    context = aero.GetMyMutableContextFromRoot(root)
    plant_context = aerobat.plant.GetMyMutableContextFromRoot(root)
    q = aerobat.plant.GetPositions(plant_context)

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
        "aero_forces_fresh_inputs_us": median_us(
            lambda: (aerobat.plant.SetPositions(plant_context, q), aero.spatial_forces_at(context))),
        "aero_forces_fresh_inputs_setup_us": median_us(lambda: aerobat.plant.SetPositions(plant_context, q)),
    }


def flapping_wall_per_sim_s(with_aero: bool, duration: float, aero_config=None) -> float:
    """Wall seconds per simulated second of `flapping_aerobat` over `duration` s after 0.01 s of warm-up."""
    simulator, _, _ = flapping_aerobat(with_aero, aero_config=aero_config)
    simulator.AdvanceTo(0.01)
    start = time.perf_counter()
    simulator.AdvanceTo(0.01 + duration)
    return (time.perf_counter() - start) / duration


def aero_simulation_overhead(duration: float = 0.2) -> dict:
    """Wall seconds per simulated second of the flapping full plant without and with Σ_Aero (the plant's
    1e-4 s step), and the difference."""
    result = {f"flapping_wall_per_sim_s_{label}": flapping_wall_per_sim_s(with_aero, duration)
              for label, with_aero in (("without_aero", False), ("with_aero", True))}
    result["aero_added_wall_per_sim_s"] = (result["flapping_wall_per_sim_s_with_aero"]
                                           - result["flapping_wall_per_sim_s_without_aero"])
    return result


def controller_solve_times(ticks: int = 100, dircol_every: int = 5, model_file=None, ipopt_every: int = 4,
                           nlp_ipopt_every: int = 10, reference_every: int = 2) -> dict:
    """Collocation-controller solve times on one recorded sequence of problems (ms) and the agreement of
    the real-time solution with the nonlinear program's optimum.

    The sequence: the default controller (`CollocationSQP`, SNOPT) closing the loop on the identified
    prediction model (integrated with its command held for each 5 ms period) through a 15° roll step at
    0.05 s; each tick's problem is recorded with its warm start (the shifted previous solution). On the
    same warm problems (the first tick, a cold start, is reported apart): "snopt" is that controller's
    solve, "ipopt" the SQP with IPOPT (every `ipopt_every`-th problem), "sqp_10" the SQP (SNOPT) with up
    to 10 iterations and no time budget, "nlp_snopt" and "nlp_ipopt" the
    nonlinear program solved by SNOPT (every problem) and IPOPT (every `nlp_ipopt_every`-th),
    "dircol" Drake's DirectCollocation with SNOPT (every `dircol_every`-th) from the same guess.

    Returns, per method, `{prefix}_{p50,p95,p99,max}_ms`, `_solves`, `_failures`, `_mean_iterations`;
    `snopt_update_{p50,p99}_ms` (warm start and solve: the controller's whole update), `snopt_cold_start_ms`;
    the agreement of the SQP with the nonlinear program solved tightly by SNOPT (optimality 1e-8, every
    `reference_every`-th problem, untimed) on the same problem and guess (`agreement_cost_rel_*`:
    (J_SQP − J_NLP)/J_NLP, `agreement_command_um_*`: max |ΔΩ_1|, `agreement_horizon_ms_max`,
    `agreement_sqp_cost_not_above`: the fraction of problems where J_SQP ≤ J_NLP (1 + 1e-6)), the same for
    `sqp_10` (`sqp_10_agreement_*`), the nonlinear program at the controller's tolerances
    (`nlp_agreement_*`) and for the SQP against
    DirectCollocation (`dircol_agreement_*`); `speedup_vs_dircol_{p50,p99}` and `speedup_vs_nlp_p50`.
    """
    import dataclasses
    import math

    import numpy as np
    from scipy.integrate import solve_ivp

    from aerobat_drake.control import (
        DEFAULT_MODEL_FILE,
        NUM_REGULATORS,
        NUM_STATES,
        Collocation,
        CollocationProgram,
        CollocationSolution,
        CollocationSQP,
        PredictionModel,
        solve_direct_collocation,
    )

    model = PredictionModel.load(model_file or DEFAULT_MODEL_FILE)
    config = Collocation()
    n = config.knots
    sqp = CollocationSQP(model, config, "snopt")
    y = np.concatenate([model.lengths_nominal, np.zeros(6), [0.0, math.radians(-10.0)], np.zeros(3)])
    phase = model.crank_angle_initial
    command, previous, previous_phase = model.lengths_nominal.copy(), None, None
    problems, sqp_solutions, updates, cold_start = [], [], [], math.nan
    for k in range(ticks):
        t = k * config.period
        reference = np.radians([15.0 if t >= 0.05 else 0.0, -10.0])
        start = time.perf_counter()
        guess = None if previous is None else sqp.shifted_guess(previous, config.period, y, previous_phase)
        solution = sqp.solve(y, phase, reference, guess=guess)
        update = time.perf_counter() - start
        if guess is None:
            cold_start = solution.wall_time
        else:
            problems.append((y.copy(), phase, reference, guess))
            sqp_solutions.append(solution)
            updates.append(update)
        if solution.success:
            command = solution.commands[0]
        if np.all(np.isfinite(solution.decision_vector)):
            previous, previous_phase = solution.decision_vector, phase

        def rhs(_, s, u=command):
            return np.append(model.derivatives(s[None, :NUM_STATES], u[None], [s[NUM_STATES]])[0], model.phase_rate)

        end = solve_ivp(rhs, (0.0, config.period), np.append(y, phase), rtol=1e-8, atol=1e-10).y[:, -1]
        y, phase = end[:NUM_STATES], end[NUM_STATES]

    def solve_all(program, every):
        return {i: program.solve(y0, phase0, reference, guess=guess)
                for i, (y0, phase0, reference, guess) in enumerate(problems) if i % every == 0}

    tight_config = dataclasses.replace(
        config, snopt_options={"Major feasibility tolerance": 1e-9, "Major optimality tolerance": 1e-8},
        snopt_int_options={**config.snopt_int_options, "Major iterations limit": 1000})
    tight = solve_all(CollocationProgram(model, tight_config, "snopt"), reference_every)
    ipopt = solve_all(CollocationSQP(model, config, "ipopt"), ipopt_every)
    converged = solve_all(CollocationSQP(model, dataclasses.replace(config, sqp_iterations=10, sqp_time_budget=0.0)),
                          1)
    nlp_snopt = solve_all(CollocationProgram(model, config, "snopt"), 1)
    nlp_ipopt = solve_all(CollocationProgram(model, config, "ipopt"), nlp_ipopt_every)
    dircol = {}
    for i, (y0, phase0, reference, guess) in enumerate(problems):
        if i % dircol_every == 0:
            states = guess[:NUM_STATES * n].reshape(n, NUM_STATES)
            commands = guess[NUM_STATES * n:(NUM_STATES + NUM_REGULATORS) * n].reshape(n, NUM_REGULATORS)
            start = CollocationSolution(states, commands, float(guess[-1]), True, 0, 0.0, 0.0, 0, "guess")
            dircol[i] = solve_direct_collocation(model, config, y0, phase0, reference, guess=start)

    def summary(prefix, solutions):
        ms = 1e3 * np.array([s.wall_time for s in solutions]) if solutions else np.full(1, math.nan)
        return {f"{prefix}_p50_ms": float(np.percentile(ms, 50)), f"{prefix}_p95_ms": float(np.percentile(ms, 95)),
                f"{prefix}_p99_ms": float(np.percentile(ms, 99)), f"{prefix}_max_ms": float(ms.max()),
                f"{prefix}_solves": len(solutions), f"{prefix}_failures": sum(not s.success for s in solutions),
                f"{prefix}_mean_iterations": float(np.mean([s.iterations for s in solutions])) if solutions else math.nan}

    def agreement(prefix, references, candidates=None):
        candidates = dict(enumerate(sqp_solutions)) if candidates is None else candidates
        pairs = [(candidates[i], other) for i, other in references.items() if other.success and i in candidates]
        if not pairs:
            return {f"{prefix}_solves": 0}
        cost = np.array([(a.cost - b.cost) / max(abs(b.cost), 1e-300) for a, b in pairs])
        command = 1e6 * np.array([np.abs(a.commands[0] - b.commands[0]).max() for a, b in pairs])
        return {f"{prefix}_cost_rel_p50": float(np.median(cost)), f"{prefix}_cost_rel_p95": float(np.percentile(cost, 95)),
                f"{prefix}_cost_rel_max": float(cost.max()), f"{prefix}_cost_rel_min": float(cost.min()),
                f"{prefix}_command_um_p50": float(np.median(command)),
                f"{prefix}_command_um_p95": float(np.percentile(command, 95)),
                f"{prefix}_command_um_max": float(command.max()),
                f"{prefix}_horizon_ms_max": float(1e3 * max(abs(a.horizon - b.horizon) for a, b in pairs)),
                f"{prefix}_sqp_cost_not_above": float(np.mean([a.cost <= b.cost * (1 + 1e-6) for a, b in pairs])),
                f"{prefix}_solves": len(pairs)}

    update_ms = 1e3 * np.array(updates) if updates else np.full(1, math.nan)
    result = {"controller_final_roll_deg": float(np.degrees(y[12])), "snopt_cold_start_ms": 1e3 * cold_start,
              "snopt_update_p50_ms": float(np.percentile(update_ms, 50)),
              "snopt_update_p99_ms": float(np.percentile(update_ms, 99))}
    result.update(summary("snopt", sqp_solutions))
    result.update(summary("ipopt", list(ipopt.values())))
    result.update(summary("sqp_10", list(converged.values())))
    result.update(summary("nlp_snopt", list(nlp_snopt.values())))
    result.update(summary("nlp_ipopt", list(nlp_ipopt.values())))
    result.update(summary("dircol", list(dircol.values())))
    result.update(agreement("agreement", tight))
    result.update(agreement("sqp_10_agreement", tight, converged))
    result.update(agreement("nlp_agreement", tight, nlp_snopt))
    result.update(agreement("dircol_agreement", dircol))
    result["speedup_vs_dircol_p50"] = result["dircol_p50_ms"] / result["snopt_p50_ms"]
    result["speedup_vs_dircol_p99"] = result["dircol_p99_ms"] / result["snopt_p99_ms"]
    result["speedup_vs_nlp_p50"] = result["nlp_snopt_p50_ms"] / result["snopt_p50_ms"]
    return result


# ----- The performance report of scripts/benchmark.py: plant, aerodynamics, controller, closed loop ------

REPORT_KEYS = (
    "plant.wall_per_sim_s", "aero.forces_fresh_inputs_us", "aero.wall_per_sim_s",
    *(f"controller.{solver}.solve_ms.{q}" for solver in ("snopt", "ipopt", "dircol_baseline")
      for q in ("p50", "p95", "p99", "max")),
    "controller.speedup_vs_dircol",
    *(f"{loop}.{key}" for loop in ("closed_loop_5s", "closed_loop_collocation_5s", "closed_loop_cascade_5s")
      for key in ("realtime_factor", "plant_alone_wall_per_sim_s", "overhead_vs_plant", "solve_ms.p50",
                  "solve_ms.p99", "solve_ms.max", "peak_rss_mb")),
    "closed_loop_20s.peak_rss_mb", "closed_loop_20s.peak_rss_vs_5s")
"""The figures every report of all SECTIONS holds (flattened, dotted keys; times in ms unless named),
besides `machine` (and `plant_step`, which only `--sections plant_step` runs)."""

SECTIONS = ("plant", "aero", "controller", "open_loop", "closed_loop", "memory", "plant_step", "profiles")
"""The parts of `benchmark_report`, in the order they run."""

DEFAULT_SECTIONS = SECTIONS[:-2]
"""What `benchmark_report` runs unless told: all but the plant-step study (four more 5 s flights) and the
fidelity profiles' study (about thirty)."""


def machine_info() -> dict:
    """Cores, CPU model and the versions of Python, Drake and NumPy."""
    import os
    import platform
    from importlib import metadata

    model = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            model = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), model)
    except OSError:
        pass
    cores = os.cpu_count()
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else cores
    return {"cores": cores, "usable_cores": usable, "cpu_model": model, "platform": platform.platform(),
            "python": platform.python_version(), "drake": metadata.version("drake"),
            "numpy": metadata.version("numpy")}


def median_over(repeats: int, measure) -> dict:
    """The median of each number in `measure()` (a dict, possibly nested) over `repeats` calls; other
    entries (text, lists) as the first call returned them."""
    if not (isinstance(repeats, int) and repeats >= 1):
        raise ValueError(f"repeats = {repeats!r} is invalid: must be an integer >= 1")
    return _medians([measure() for _ in range(repeats)])


def _medians(samples: list[dict]) -> dict:
    def median(key, value):
        if isinstance(value, dict):
            return _medians([sample[key] for sample in samples])
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return statistics.median(sample[key] for sample in samples)
        return value

    return {key: median(key, value) for key, value in samples[0].items()}


def plant_and_aero_costs(repeats: int = 3, duration: float = 0.2, step_repeats: int = 3000) -> dict:
    """The flapping full plant without aerodynamics (wall s per simulated s, `aero_simulation_overhead`) and
    Σ_Aero's cost: its spatial forces after a change of the plant state (µs, the state change itself
    subtracted; `aero_step_cost`), and the wall time it adds per simulated second."""
    overhead = median_over(repeats, lambda: aero_simulation_overhead(duration))

    def forces():
        cost = aero_step_cost(step_repeats)
        return {"forces_fresh_inputs_us": (cost["aero_forces_fresh_inputs_us"]
                                           - cost["aero_forces_fresh_inputs_setup_us"])}

    return {"plant": {"wall_per_sim_s": overhead["flapping_wall_per_sim_s_without_aero"], "duration_s": duration},
            "aero": {**median_over(repeats, forces),
                     "wall_per_sim_s": overhead["aero_added_wall_per_sim_s"],
                     "plant_with_aero_wall_per_sim_s": overhead["flapping_wall_per_sim_s_with_aero"]}}


def controller_costs(repeats: int = 3, ticks: int = 100, dircol_every: int = 5) -> dict:
    """`controller_solve_times` (one recorded sequence of `ticks` problems per repeat; SNOPT, IPOPT, and
    Drake's DirectCollocation on every `dircol_every`-th problem): each figure the median over the repeats,
    and the DirectCollocation p50 over the SNOPT p50."""
    times = median_over(repeats, lambda: controller_solve_times(ticks=ticks, dircol_every=dircol_every))

    def solver(prefix, failures):
        out = {"solve_ms": {q: times[f"{prefix}_{q}_ms"] for q in ("p50", "p95", "p99", "max")},
               "solves": times[f"{prefix}_solves"], "failures": times[failures]}
        for count in ("iterations", "evaluations"):  # the solver's work per solve, where reported
            if f"{prefix}_mean_{count}" in times:
                out[f"mean_{count}"] = times[f"{prefix}_mean_{count}"]
        return out

    return {"snopt": solver("snopt", "snopt_failures"), "ipopt": solver("ipopt", "ipopt_failures"),
            "dircol_baseline": solver("dircol", "dircol_failures"),
            "speedup_vs_dircol": times["dircol_p50_ms"] / times["snopt_p50_ms"], "ticks": ticks}


def open_loop_cost(repeats: int = 3, duration: float = 0.2) -> dict:
    """The banking turn's diagram without the controller (plant, Σ_Aero, regulators holding their commands,
    loggers; `build_diagram` + `simulate`): wall s per simulated s, median over `repeats` runs."""
    from aerobat_drake.diagram import build_diagram, simulate
    from aerobat_drake.scenario import Scenario

    def run():
        result = simulate(build_diagram(Scenario(duration=duration, control=False)))
        return {"wall_per_sim_s": result.wall_time / duration}

    return {**median_over(repeats, run), "duration_s": duration}


CLOSED_LOOP_SCENARIOS = {"free_flight": None, "roll_stand": "roll_gimbal.yaml",
                         "free_flight_cascade": "banking_turn_cascade.yaml"}
"""The closed loops the report times: the default scenario (the banking turn in free flight, the cycle MPC),
the roll test stand (scenarios/roll_gimbal.yaml: the paper's collocation controller at 200 Hz) and the
banking turn flown by the cascade (scenarios/banking_turn_cascade.yaml: the cycle MPC once per wing beat,
the collocation controller at 200 Hz inside it)."""


def closed_loop_scenario(name: str, duration: float, plant_step: float | None = None, roll_offset: float = 0.0):
    """The Scenario of CLOSED_LOOP_SCENARIOS[`name`] flown for `duration` s, at `plant_step` (s; None: its
    own), its initial roll changed by `roll_offset` (rad)."""
    import dataclasses

    from aerobat_drake.scenario import SCENARIO_DIRECTORY, Scenario, load_scenario

    if name not in CLOSED_LOOP_SCENARIOS:
        raise ValueError(f"closed-loop scenario {name!r} is unknown: choose from {sorted(CLOSED_LOOP_SCENARIOS)}")
    filename = CLOSED_LOOP_SCENARIOS[name]
    scenario = Scenario() if filename is None else load_scenario(SCENARIO_DIRECTORY / filename)
    scenario.duration = duration
    if plant_step is not None:
        scenario.plant = dataclasses.replace(scenario.plant, time_step=plant_step)
    scenario.initial.roll_pitch_yaw[0] += roll_offset
    return scenario


def closed_loop_run(duration: float, scenario: str = "free_flight", plant_step: float | None = None,
                    metrics: bool = False, roll_offset: float = 0.0) -> dict:
    """One closed loop (`closed_loop_scenario`) through `build_diagram` and `simulate`, and the plant alone
    (`flapping_aerobat` without aerodynamics, 0.3 s) just before and just after it in the same process.

    Returns the simulation's wall s, realtime factor and wall s per simulated s; the plant alone's wall s
    per simulated s (the mean of before and after) and `overhead_vs_plant`, the ratio of the two; the
    controller's solves, failures and solve times in the loop (`solve_ms` p50, p99, max; the cascade's: its
    inner loop's), and with a controller of two loops each loop's apart (`controllers`, analysis.solve_summary);
    the peak resident memory of this process (MB); with `metrics`, the banking-turn metrics of the flight.
    """
    import resource

    import numpy as np

    from aerobat_drake.control import LOOP_STATISTICS, STATISTICS
    from aerobat_drake.diagram import build_diagram, simulate
    from aerobat_drake.outputs.metrics import run_metrics, solve_summary, solve_times

    before = flapping_wall_per_sim_s(False, 0.3)
    handles = build_diagram(closed_loop_scenario(scenario, duration, plant_step, roll_offset))
    result = simulate(handles)
    plant = 0.5 * (before + flapping_wall_per_sim_s(False, 0.3))
    context = result.simulator.get_context()
    statistics = handles.loggers["solve_statistics"].FindLog(context).data().T
    solve_ms = 1e3 * solve_times(statistics)
    report = {"wall_s": result.wall_time, "realtime_factor": duration / result.wall_time,
              "wall_per_sim_s": result.wall_time / duration, "plant_alone_wall_per_sim_s": plant,
              "overhead_vs_plant": result.wall_time / duration / plant,
              "solves": int(statistics[-1, STATISTICS.index("solves")]),
              "failures": int(statistics[-1, STATISTICS.index("failures")]),
              "solve_ms": {"p50": float(np.percentile(solve_ms, 50)), "p99": float(np.percentile(solve_ms, 99)),
                           "max": float(solve_ms.max())} if solve_ms.size else {},
              "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}
    loops = {loop: solve_summary(handles.loggers[name].FindLog(context).data().T)
             for loop, name in LOOP_STATISTICS.items() if name in handles.loggers}
    if loops:
        report["controllers"] = loops
    if metrics:
        report["metrics"] = run_metrics(handles, result)[1]
    return report


def closed_loop_in_child(duration: float, scenario: str = "free_flight", plant_step: float | None = None,
                         metrics: bool = False, roll_offset: float = 0.0) -> dict:
    """`closed_loop_run` in a fresh Python process, so that its peak memory is that run's alone."""
    import json
    import subprocess
    import sys

    code = ("import json; from aerobat_drake.studies.benchmark import closed_loop_run; "
            f"print(json.dumps(closed_loop_run({float(duration)!r}, {scenario!r}, {plant_step!r}, {metrics!r}, "
            f"{float(roll_offset)!r})))")
    child = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    if child.returncode != 0:
        raise RuntimeError(f"the closed loop '{scenario}' of {duration} s failed in its process "
                           f"(exit {child.returncode}):\n{child.stderr[-3000:]}")
    return json.loads(child.stdout.strip().splitlines()[-1])


PLANT_STEPS = (1e-4, 2e-4, 5e-4)
"""The plant steps of the plant-step study, s (the first is the paper's)."""

PLANT_STEP_METRICS = ("roll_rms_error_deg", "roll_max_abs_error_deg", "pitch_mean_deg", "pitch_osc_amplitude_deg",
                      "course_change_deg", "loop_closure_max_gap_m")
"""The banking-turn metrics the plant-step study compares."""


NOISE_ROLL_OFFSET = 1e-4
"""The start's roll change of the plant-step study's noise run, rad (0.006°)."""


def plant_step_study(duration: float = 5.0, steps=PLANT_STEPS) -> dict:
    """The banking turn (free flight) at each plant step in `steps`, each in its own process: its metrics
    (PLANT_STEP_METRICS, the altitude change, the MPC's failures and the regulator clamps), wall time and
    realtime factor, keyed by the step in µs ("step_100us"); and the noise of those metrics, the same flight
    at the first step from a start rolled by NOISE_ROLL_OFFSET ("step_100us_rolled_start")."""
    study = {}
    runs = [(f"step_{round(step * 1e6)}us", step, 0.0) for step in steps]
    runs.append((f"step_{round(steps[0] * 1e6)}us_rolled_start", steps[0], NOISE_ROLL_OFFSET))
    for name, step, roll_offset in runs:
        run = closed_loop_in_child(duration, "free_flight", step, metrics=True, roll_offset=roll_offset)
        m = run["metrics"]
        study[name] = {
            **{key: m[key] for key in PLANT_STEP_METRICS}, "altitude_change_m": m["displacement_m"][2],
            "mpc_failures": m["mpc"]["failures"], "regulator_clamps": m["regulator_clamps"],
            "wall_s": run["wall_s"], "realtime_factor": run["realtime_factor"],
            "overhead_vs_plant": run["overhead_vs_plant"]}
    return study


def benchmark_report(repeats: int = 3, quick: bool = False, controller_ticks: int | None = None,
                     sections=DEFAULT_SECTIONS, progress=None) -> dict:
    """The whole report (nested dicts; `flatten_report` gives the dotted keys of REPORT_KEYS).

    Args:
        repeats: runs per figure (each figure is their median; the 20 s flight and the plant-step study
            run once).
        quick: a smoke test on tiny settings (1 repeat unless given, short simulations, 3 controller
            ticks); the closed-loop entries keep their names and record the durations they ran.
        controller_ticks: problems in the controller's recorded sequence (default 100; quick: 3).
        sections: the parts to run, from SECTIONS.
        progress: called with a short message before each part (e.g. print).
    """
    unknown = set(sections) - set(SECTIONS)
    if unknown:
        raise ValueError(f"sections {sorted(unknown)} are unknown: choose from {SECTIONS}")
    note = progress or (lambda message: None)
    plant_s, step_repeats, open_loop_s = (0.02, 200, 0.02) if quick else (0.2, 3000, 0.2)
    loop_s, long_s, study_s = (0.02, 0.08, 0.02) if quick else (5.0, 20.0, 5.0)
    ticks = controller_ticks if controller_ticks is not None else (3 if quick else 100)
    report = {"machine": machine_info(),
              "settings": {"repeats": repeats, "quick": quick, "controller_ticks": ticks,
                           "closed_loop_durations_s": {"closed_loop_5s": loop_s, "closed_loop_20s": long_s},
                           "plant_step_s": 1e-4}}
    if "plant" in sections or "aero" in sections:
        note(f"plant and aerodynamics ({repeats} × {plant_s} s of flapping)")
        report.update(plant_and_aero_costs(repeats, plant_s, step_repeats))
    if "controller" in sections:
        note(f"controller ({repeats} × {ticks} problems, SNOPT, IPOPT and DirectCollocation)")
        report["controller"] = controller_costs(repeats, ticks, dircol_every=3 if quick else 5)
    if "open_loop" in sections:
        note(f"open loop ({repeats} × {open_loop_s} s)")
        report["open_loop"] = open_loop_cost(repeats, open_loop_s)
    if "closed_loop" in sections or "memory" in sections:
        for name, scenario in (("closed_loop_5s", "free_flight"), ("closed_loop_collocation_5s", "roll_stand"),
                               ("closed_loop_cascade_5s", "free_flight_cascade")):
            note(f"closed loop '{scenario}' ({repeats} × {loop_s} s, each in its own process with the plant alone)")
            report[name] = {**median_over(repeats, lambda scenario=scenario: closed_loop_in_child(loop_s, scenario)),
                            "duration_s": loop_s, "scenario": scenario}
    if "memory" in sections:
        note(f"closed loop 'free_flight' for {long_s} s (peak memory)")
        report["closed_loop_20s"] = {**closed_loop_in_child(long_s), "duration_s": long_s, "scenario": "free_flight"}
        report["closed_loop_20s"]["peak_rss_vs_5s"] = (report["closed_loop_20s"]["peak_rss_mb"]
                                                       / report["closed_loop_5s"]["peak_rss_mb"])
    if "plant_step" in sections:
        note(f"plant-step study (the free flight for {study_s} s at plant steps {PLANT_STEPS} s)")
        report["plant_step"] = plant_step_study(study_s)
    if "profiles" in sections:
        from aerobat_drake.studies.fidelity_study import compare_profiles, fidelity_sweep

        note(f"fidelity profiles ({repeats} × each profile on each study flight, {study_s} s)")
        report["profiles"] = compare_profiles(repeats, study_s, progress=note)
        note(f"fidelity sweep (the free flight, {study_s} s, each point between two paper flights)")
        report["profiles"]["sweep"] = fidelity_sweep(study_s, progress=note)
    return report


def flatten_report(report: dict, prefix: str = "") -> dict:
    """The report's entries under dotted keys ("controller.snopt.solve_ms.p50": value)."""
    flat = {}
    for key, value in report.items():
        if isinstance(value, dict):
            flat.update(flatten_report(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat
