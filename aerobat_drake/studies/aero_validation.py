"""Σ_Aero against a panel method: the plain-wing harness (aero/plain_wing.py) and PteraSoftware's unsteady
ring-vortex lattice method on the same wing and motions (`aerobat-validate-aero`, scripts/validate_aero.py).

The wing is the robot's extended wing as a flat rectangle (span 0.414 m, chord 0.1155 m, aspect ratio 3.6,
16 strips), its halves hinged at their root chord lines 1 mm either side of the centre line (PteraSoftware
mirrors a wing whose root is off the symmetry plane as two wings, which may then flap), flying at 2.5 m/s
at 5° incidence, in four cases: steady, and flapping ±30° at 2 Hz, ±15° and ±30° at 10 Hz (φ = Φ sin 2πft,
tips up first). Both sides are inviscid: Σ_Aero's drag fit is off. The panel method: 6 × 12 uniform
panels a wing (chordwise × spanwise), a prescribed wake, 60 steps a cycle for 3 cycles (the last one
compared; the steady case 120 steps of c/(6U), a wake of 20 chords), and a convergence run 1.5 times finer
in panels and steps. Its results are cached as JSON beside the report (one file per run, named by its
parameters), so that a rerun only flies Σ_Aero (a second per case and model variant) and an interrupted
run resumes; PteraSoftware is needed only for runs not in the cache.

Per case and Σ_Aero variant (`VARIANTS`: the paper's model and its options): the cycle-mean lift and
thrust (forces along +z and +x of W), the lift's first harmonic (amplitude, and the phase of its peak in
the cycle, 0–360°), and the RMS difference of the two lift histories over the cycle as a share of the
panel method's first-harmonic amplitude.

The command's other sections: `option_costs`, Σ_Aero's step with each variant against the paper model's on
the flapping robot, in one process; and `flight_comparison`, the free robot's periodic flight and the default
banking turn with each variant (the cycle MPC on the paper model's flap-cycle map, and for the variant with
every option also on that model's own map, `flap_cycle_model_with`), each flight cached.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.metadata
import importlib.util
import json
import math
import time
from pathlib import Path

import numpy as np

from aerobat_drake.aero.indicial_aero import AeroConfig
from aerobat_drake.aero.plain_wing import PlainWing, PlainWingMotion, fly_plain_wing, reduced_frequency
from aerobat_drake.config import ConfigError
from aerobat_drake.io import write_json_atomically
from aerobat_drake.outputs.plotting import _new_figure, save_figure

PANEL_METHOD = "pterasoftware"
PANEL_METHOD_VERSION = "5.1.0"
PANEL_METHOD_MISSING = ("the panel method is not installed: these runs need PteraSoftware 5.1.0 "
                        "(pip install -e '.[uvlm]', about 1.5 GB); {missing} of the panel runs are not in the "
                        "cache {cache}")

NO_DRAG = [0.0, 0.0, 2.04, -9.82]
"""Σ_Aero's drag fit off (d0 = d1 = 0): both sides inviscid."""

VARIANTS = {
    "paper": {},
    "added_mass": dict(added_mass=True, three_quarter_chord=True),
    "unsteady_lifting_line": dict(unsteady_lifting_line=True),
    "induced_drag": dict(induced_drag=True),
    "all": dict(added_mass=True, three_quarter_chord=True, unsteady_lifting_line=True, induced_drag=True),
}
"""Σ_Aero's variants: AeroConfig fields over the paper's model. "added_mass" is Theodorsen's 2-D strip (the
three-quarter chord changes nothing here: the halves turn about their chords); "all" is every option."""


@dataclasses.dataclass(frozen=True)
class ValidationCase:
    """One prescribed motion of the plain wing."""

    name: str
    flap_amplitude_deg: float
    """Φ, each half about its hinge line; 0: steady flight."""
    frequency: float
    """f, Hz (for the steady case, only the period Σ_Aero is flown over)."""

    @property
    def steady(self) -> bool:
        return self.flap_amplitude_deg == 0.0


CASES = (ValidationCase("steady_5deg", 0.0, 10.0), ValidationCase("flap_30deg_2Hz", 30.0, 2.0),
         ValidationCase("flap_15deg_10Hz", 15.0, 10.0), ValidationCase("flap_30deg_10Hz", 30.0, 10.0))


@dataclasses.dataclass
class ValidationConfig:
    """The comparison's wing, flight and resolutions (SI units)."""

    wing: PlainWing = dataclasses.field(default_factory=lambda: PlainWing(root_offset=0.001))
    speed: float = 2.5
    """U, m/s."""
    incidence_deg: float = 5.0
    chordwise_panels: int = 6
    """The panel method's panels a wing along the chord (uniform)."""
    spanwise_panels: int = 12
    """... and along the span, a wing (uniform; Σ_Aero has wing.strips / 2 strips a wing)."""
    steps_per_cycle: int = 60
    cycles: int = 3
    """Flapping cycles the panel method runs from rest; the last one is compared."""
    steady_steps: int = 120
    """The steady case's steps, each of c/(chordwise_panels · U): a wake of steady_steps/chordwise_panels chords."""
    refinement: float = 1.5
    """The convergence run's factor on the panels (each direction) and the steps."""
    aero_time_step: float = 1e-4
    """Σ_Aero's step, s: the robot's plant step."""

    def motion(self, case: ValidationCase) -> PlainWingMotion:
        return PlainWingMotion(speed=self.speed, incidence=math.radians(self.incidence_deg), frequency=case.frequency,
                               flap_amplitude=math.radians(case.flap_amplitude_deg))


# ----- the panel method


def panel_parameters(config: ValidationConfig, case: ValidationCase, fine: bool) -> dict:
    """What a panel run depends on (the cache's key)."""
    factor = config.refinement if fine else 1.0
    wing = config.wing
    return {"method": f"{PANEL_METHOD} {PANEL_METHOD_VERSION} UnsteadyRingVortexLatticeMethodSolver, prescribed wake",
            "case": dataclasses.asdict(case), "span": wing.span, "chord": wing.chord, "root_offset": wing.root_offset,
            "speed": config.speed, "incidence_deg": config.incidence_deg, "air_density": AeroConfig().air_density,
            "chordwise_panels": round(factor * config.chordwise_panels),
            "spanwise_panels": round(factor * config.spanwise_panels),
            "steps_per_cycle": round(factor * config.steps_per_cycle), "cycles": config.cycles,
            "steady_steps": round(factor * config.steady_steps)}


def panel_cache_path(cache: Path, parameters: dict) -> Path:
    key = hashlib.sha256(json.dumps(parameters, sort_keys=True).encode()).hexdigest()[:12]
    return cache / f"{parameters['case']['name']}_{parameters['chordwise_panels']}x{parameters['spanwise_panels']}_{key}.json"


def panel_method_available() -> bool:
    return importlib.util.find_spec(PANEL_METHOD) is not None


def run_panel_method(parameters: dict) -> dict:
    """Runs PteraSoftware on the case of `parameters` (`panel_parameters`): {"time", "lift", "thrust" (N, at
    each step, the force along +z and +x of W), "wall_s", "parameters"}. Its wind axes are x forward and z
    down: lift = −F_z, thrust = F_x."""
    import pterasoftware as ps  # the optional extra: only here

    if importlib.metadata.version(PANEL_METHOD) != PANEL_METHOD_VERSION:
        raise ConfigError(f"the panel method is PteraSoftware {importlib.metadata.version(PANEL_METHOD)}; this "
                          f"comparison was set up for {PANEL_METHOD_VERSION} (pip install -e '.[uvlm]')")
    case = parameters["case"]
    half_span, root_offset, chord = 0.5 * parameters["span"], parameters["root_offset"], parameters["chord"]
    period = 1.0 / case["frequency"]

    def section(panels, y):
        return ps.geometry.wing_cross_section.WingCrossSection(
            airfoil=ps.geometry.airfoil.Airfoil(name="naca0012"), num_spanwise_panels=panels, chord=chord,
            Lp_Wcsp_Lpp=(0.0, y, 0.0), angles_Wcsp_to_Wcs_ixyz=(0.0, 0.0, 0.0),
            spanwise_spacing="uniform" if panels else None, control_surface_symmetry_type="symmetric")

    # A flat plate (the NACA 0012's camber line is straight), its root off the symmetry plane: two wings.
    wing = ps.geometry.wing.Wing(
        wing_cross_sections=[section(parameters["spanwise_panels"], 0.0), section(None, half_span - root_offset)],
        name="plate", Ler_Gs_Cgs=(0.0, root_offset, 0.0), symmetric=True, symmetryNormal_G=(0.0, 1.0, 0.0),
        symmetryPoint_G_Cg=(0.0, 0.0, 0.0), num_chordwise_panels=parameters["chordwise_panels"],
        chordwise_spacing="uniform")
    airplane = ps.geometry.airplane.Airplane(wings=[wing], name="plain wing")
    wing_movements = []
    for each in airplane.wings:
        sections = [ps.movements.wing_cross_section_movement.WingCrossSectionMovement(base_wing_cross_section=s)
                    for s in each.wing_cross_sections]
        flap = {} if not case["flap_amplitude_deg"] else dict(
            ampAngles_Gs_to_Wn_ixyz=(case["flap_amplitude_deg"], 0.0, 0.0), periodAngles_Gs_to_Wn_ixyz=(period, 0.0, 0.0))
        wing_movements.append(ps.movements.wing_movement.WingMovement(
            base_wing=each, wing_cross_section_movements=sections, **flap))  # about the root leading point's x axis
    operating_point = ps.operating_point.OperatingPoint(rho=parameters["air_density"], vCg__E=parameters["speed"],
                                                        alpha=parameters["incidence_deg"], beta=0.0)
    movement_kwargs = (dict(delta_time=chord / (parameters["chordwise_panels"] * parameters["speed"]),
                            num_steps=parameters["steady_steps"]) if not case["flap_amplitude_deg"] else
                       dict(delta_time=period / parameters["steps_per_cycle"], num_cycles=parameters["cycles"]))
    movement = ps.movements.movement.Movement(
        airplane_movements=[ps.movements.airplane_movement.AirplaneMovement(base_airplane=airplane,
                                                                            wing_movements=wing_movements)],
        operating_point_movement=ps.movements.operating_point_movement.OperatingPointMovement(
            base_operating_point=operating_point), **movement_kwargs)
    solver = ps.unsteady_ring_vortex_lattice_method.UnsteadyRingVortexLatticeMethodSolver(
        unsteady_problem=ps.problems.UnsteadyProblem(movement=movement))
    start = time.perf_counter()
    solver.run(prescribed_wake=True, calculate_streamlines=False, show_progress=False)
    wall = time.perf_counter() - start
    forces = np.array([problem.airplanes[0].forces_W for problem in solver.steady_problems])
    return {"time": (np.arange(len(forces)) * movement.delta_time).tolist(), "lift": (-forces[:, 2]).tolist(),
            "thrust": forces[:, 0].tolist(), "wall_s": wall, "parameters": parameters}


def panel_run(config: ValidationConfig, case: ValidationCase, fine: bool, cache: Path) -> dict:
    """The panel run of `case` from the cache, or run now and cached (atomically)."""
    parameters = panel_parameters(config, case, fine)
    path = panel_cache_path(cache, parameters)
    if path.exists():
        return json.loads(path.read_text())
    result = run_panel_method(parameters)
    write_json_atomically(path, result)
    return result


def missing_panel_runs(config: ValidationConfig, cases, convergence: bool, cache: Path) -> list[Path]:
    """The cache files of the panel runs still to run."""
    return [panel_cache_path(cache, panel_parameters(config, case, fine)) for case in cases
            for fine in ((False, True) if convergence else (False,))
            if not panel_cache_path(cache, panel_parameters(config, case, fine)).exists()]


# ----- the comparison


def last_cycle(time_s, values, period: float) -> tuple[np.ndarray, np.ndarray]:
    """The samples of the last whole period (of `period` s ending at the last sample)."""
    time_s, values = np.asarray(time_s), np.asarray(values)
    keep = time_s > time_s[-1] - period + 1e-9
    return time_s[keep], values[keep]


def first_harmonic(time_s, values, period: float) -> complex:
    """X₁ such that values ≈ mean + Re(X₁ e^{iωt}) over whole periods of equally spaced samples."""
    return complex(2.0 * np.mean(np.asarray(values) * np.exp(-2j * math.pi * np.asarray(time_s) / period)))


def cycle_summary(time_s, lift, thrust, period: float) -> dict:
    """Cycle means of lift and thrust (N), the lift's first-harmonic amplitude (N) and its peak's phase in
    the cycle (deg, 0–360: the peak of Re(X₁ e^{iωt}) is at ωt = −arg X₁)."""
    harmonic = first_harmonic(time_s, lift, period)
    return {"mean_lift": float(np.mean(lift)), "mean_thrust": float(np.mean(thrust)),
            "lift_first_harmonic": abs(harmonic), "lift_peak_phase_deg": float(-math.degrees(np.angle(harmonic)) % 360.0)}


def lift_rms_difference(model_time, model_lift, panel_time, panel_lift, period: float) -> float:
    """RMS over the panel method's samples of a cycle of (Σ_Aero's lift, interpolated periodically at the
    same phases) − (the panel method's), N."""
    at = np.interp(np.mod(panel_time, period), np.mod(model_time, period), model_lift, period=period)
    return float(np.sqrt(np.mean((at - np.asarray(panel_lift)) ** 2)))


def compare(model: dict, panel: dict, steady: bool) -> dict:
    """Σ_Aero's summary against the panel method's: ratios of the means, the harmonic's amplitude ratio and
    phase difference (deg, Σ_Aero − panel, in (−180, 180]), and the lift's RMS difference over the panel
    method's harmonic amplitude."""
    out = {"mean_lift_ratio": model["mean_lift"] / panel["mean_lift"],
           "mean_thrust_ratio": model["mean_thrust"] / panel["mean_thrust"]}
    if not steady:
        out["lift_first_harmonic_ratio"] = model["lift_first_harmonic"] / panel["lift_first_harmonic"]
        out["lift_peak_phase_difference_deg"] = float(
            (model["lift_peak_phase_deg"] - panel["lift_peak_phase_deg"] + 180.0) % 360.0 - 180.0)
        out["lift_rms_difference_share"] = model["lift_rms_difference"] / panel["lift_first_harmonic"]
    return out


def sigma_aero_run(config: ValidationConfig, case: ValidationCase, variant: str) -> dict:
    """Σ_Aero in the harness on `case`: two cycles from the periodic lag response, the last one kept:
    {"time", "lift", "thrust", "wall_s"}."""
    motion = config.motion(case)
    start = time.perf_counter()
    history = fly_plain_wing(config.wing, motion, AeroConfig(drag_fit=NO_DRAG, **VARIANTS[variant]), cycles=2,
                             steps_per_cycle=round(motion.period / config.aero_time_step)).last_cycle()
    return {"time": history.time, "lift": history.force_W[:, 2], "thrust": history.force_W[:, 0],
            "wall_s": time.perf_counter() - start}


def validate(config: ValidationConfig, cases=CASES, variants=tuple(VARIANTS), convergence: bool = True,
             cache: Path = Path("results/validate_aero/panel_method")) -> dict:
    """The whole comparison (module docstring): per case the panel method's summary (and its finer run's),
    and per Σ_Aero variant its summary, its comparison and its wall time. Runs the panel method for what the
    cache lacks (ConfigError, one line, if PteraSoftware is not installed)."""
    missing = missing_panel_runs(config, cases, convergence, cache)
    if missing and not panel_method_available():
        raise ConfigError(PANEL_METHOD_MISSING.format(missing=len(missing), cache=cache))
    report = {"config": dataclasses.asdict(config), "variants": {v: VARIANTS[v] for v in variants}, "cases": {}}
    for case in cases:
        period = 1.0 / case.frequency
        entry = {"reduced_frequency": None if case.steady else reduced_frequency(config.wing, config.motion(case)),
                 "period": period}
        panels = {}
        for fine in ((False, True) if convergence else (False,)):
            run = panel_run(config, case, fine, cache)
            t, lift = last_cycle(run["time"], run["lift"], period)
            _, thrust = last_cycle(run["time"], run["thrust"], period)
            summary = cycle_summary(t, lift, thrust, period) if not case.steady else {
                "mean_lift": float(lift[-1]), "mean_thrust": float(thrust[-1])}  # (its final, settled step)
            parameters = run["parameters"]
            panels["fine" if fine else "base"] = dict(
                summary, wall_s=run["wall_s"], time=t.tolist(), lift=lift.tolist(), thrust=thrust.tolist(),
                panels=[parameters["chordwise_panels"], parameters["spanwise_panels"]],
                steps_per_cycle=None if case.steady else parameters["steps_per_cycle"])
        if convergence:  # relative changes, and the peak phase's in degrees
            entry["panel_convergence"] = {key: panels["fine"][key] / panels["base"][key] - 1.0
                                          for key in ("mean_lift", "mean_thrust", "lift_first_harmonic")
                                          if key in panels["base"]}
            if not case.steady:
                entry["panel_convergence"]["lift_peak_phase_deg"] = float(
                    (panels["fine"]["lift_peak_phase_deg"] - panels["base"]["lift_peak_phase_deg"] + 180.0) % 360.0 - 180.0)
        entry["panel_method"] = panels
        panel = panels["base"]
        entry["variants"] = {}
        for variant in variants:
            run = sigma_aero_run(config, case, variant)
            summary = cycle_summary(run["time"], run["lift"], run["thrust"], period)
            if not case.steady:
                summary["lift_rms_difference"] = lift_rms_difference(run["time"], run["lift"], panel["time"],
                                                                     panel["lift"], period)
            else:
                summary = {k: summary[k] for k in ("mean_lift", "mean_thrust")}
            entry["variants"][variant] = dict(summary, comparison=compare(summary, panel, case.steady),
                                              wall_s=run["wall_s"], time=run["time"][::10].tolist(),
                                              lift=run["lift"][::10].tolist(), thrust=run["thrust"][::10].tolist())
        report["cases"][case.name] = entry
    return report


# ----- the report


def markdown_report(report: dict) -> str:
    """One table per Σ_Aero variant in the issue's layout, and the panel method's convergence."""
    lines = ["# Σ_Aero against the panel method (inviscid, plain wing AR 3.6, U = 2.5 m/s, 5° incidence)", ""]
    for variant in report["variants"]:
        lines += [f"## Σ_Aero variant `{variant}`: {report['variants'][variant] or 'the paper model'}", "",
                  "| case (k) | mean lift Σ_Aero / panel | lift first harmonic: Σ_Aero / panel | lift history RMS "
                  "difference | mean thrust Σ_Aero / panel | Σ_Aero / panel wall time |",
                  "|---|---|---|---|---|---|"]
        for name, entry in report["cases"].items():
            model, panel = entry["variants"][variant], entry["panel_method"]["base"]
            k = "" if entry["reduced_frequency"] is None else f" ({entry['reduced_frequency']:.2f})"
            harmonic = rms = "—"
            if "lift_first_harmonic" in model:
                harmonic = (f"{model['lift_first_harmonic']:.3f} N at {model['lift_peak_phase_deg']:.0f}° / "
                            f"{panel['lift_first_harmonic']:.3f} N at {panel['lift_peak_phase_deg']:.0f}°")
                rms = f"{100 * model['comparison']['lift_rms_difference_share']:.0f} % of the panel's amplitude"
            lines.append(f"| {name}{k} | {model['mean_lift']:.4f} / {panel['mean_lift']:.4f} N | {harmonic} | {rms} | "
                         f"{model['mean_thrust']:.4f} / {panel['mean_thrust']:.4f} N | "
                         f"{model['wall_s']:.2f} / {panel['wall_s']:.1f} s |")
        lines.append("")
    if any("panel_convergence" in e for e in report["cases"].values()):
        lines += ["## The panel method's convergence: the finer run against the base run", "",
                  "| case | panels a wing (steps a cycle), base / fine | mean lift | mean thrust | lift first harmonic: "
                  "amplitude, peak phase | panel wall time, base / fine |", "|---|---|---|---|---|---|"]
        for name, entry in report["cases"].items():
            change = entry["panel_convergence"]
            base, fine = entry["panel_method"]["base"], entry["panel_method"]["fine"]
            cells = [f"{100 * change[key]:+.1f} %" for key in ("mean_lift", "mean_thrust")]
            cells.append(f"{100 * change['lift_first_harmonic']:+.1f} %, {change['lift_peak_phase_deg']:+.1f}°"
                         if "lift_first_harmonic" in change else "—")
            cells.append(f"{base['wall_s']:.0f} / {fine['wall_s']:.0f} s")
            lines.append(f"| {name} | {_resolution(base)} / {_resolution(fine)} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def _resolution(run: dict) -> str:
    steps = "" if run["steps_per_cycle"] is None else f" ({run['steps_per_cycle']})"
    return "×".join(map(str, run["panels"])) + steps


def plot_report(report: dict, path: Path):
    """Lift and thrust over the last cycle, each flapping case a column: the panel method (base and fine) and
    each Σ_Aero variant. None (no file) without a flapping case."""
    cases = [name for name, entry in report["cases"].items() if entry["reduced_frequency"] is not None]
    if not cases:
        return None
    figure = _new_figure(3.4 * len(cases) + 0.5, 6.2)
    axes = figure.subplots(2, len(cases), sharex=True, squeeze=False)
    colours = dict(zip(report["variants"], ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:red")))
    for column, name in enumerate(cases):
        entry = report["cases"][name]
        for row, quantity in enumerate(("lift", "thrust")):
            ax = axes[row, column]
            for label, style in (("base", dict(color="black", linewidth=2.2)), ("fine", dict(color="grey", linestyle="--"))):
                if label in entry["panel_method"]:
                    run = entry["panel_method"][label]
                    ax.plot(*_by_phase(run["time"], run[quantity], entry["period"]),
                            label=f"panel method {'×'.join(map(str, run['panels']))}", **style)
            for variant, colour in colours.items():
                run = entry["variants"][variant]
                ax.plot(*_by_phase(run["time"], run[quantity], entry["period"]), color=colour, linewidth=1.2,
                        label=f"Σ_Aero {variant}")
            ax.grid(True, alpha=0.3)
            if row == 0:
                ax.set_title(f"{name} (k = {entry['reduced_frequency']:.2f})")
            else:
                ax.set_xlabel("phase of the flap cycle, ° (φ = Φ sin ωt)")
            if column == 0:
                ax.set_ylabel(f"{quantity}, N")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="outside lower center", ncol=4, fontsize=8)
    return save_figure(figure, path)


def _by_phase(time_s, values, period: float) -> tuple[np.ndarray, np.ndarray]:
    """A cycle's samples ordered by their phase in the cycle, 0–360°."""
    phase = 360.0 * np.mod(np.asarray(time_s), period) / period
    order = np.argsort(phase)
    return phase[order], np.asarray(values)[order]


# ----- what the options change in flight, and what they cost


def free_flight_with(variant: str, cache: Path) -> dict:
    """The free robot's periodic flight with Σ_Aero's `variant` (with its drag fit, as it flies), at the
    default scenario's lengths (trim.free_flight_lengths), searched from the paper model's periodic flight
    (models/trim.json) by flap_cycle.periodic_orbit; cached in `cache` as a trim file (its "free_flight"
    entry, the format InitialCondition.from_trim reads). Returns that entry."""
    path = cache / f"free_flight_{variant}.json"
    if path.exists():
        return json.loads(path.read_text())["free_flight"]
    from aerobat_drake.flight.flap_cycle import periodic_orbit
    from aerobat_drake.flight.trim import TRIM_FILE

    start = time.perf_counter()
    scenario, handles, cycle_map = _flap_cycle_map(variant)
    lengths = np.asarray(scenario.trim.free_flight_lengths)
    x0 = np.asarray(json.loads(TRIM_FILE.read_text())["free_flight"]["state"])
    xi0 = cycle_map.run(x0, np.tile(lengths, 2), np.zeros(handles.aero.num_lag_states())).xi_periodic
    x, cycle = periodic_orbit(cycle_map, lengths, x0, xi0)
    v = cycle.mean_velocity_W
    flight = {"state": x.tolist(), "regulator_lengths": lengths.tolist(), "wagner_states": cycle.xi_periodic.tolist(),
              "mean_pitch": float(cycle.mean_roll_pitch[1]), "mean_velocity": v.tolist(),
              "pitch_range": list(cycle.pitch_range), "speed": float(math.hypot(v[0], v[1])), "climb_rate": float(v[2]),
              "wall_s": time.perf_counter() - start, "aero": VARIANTS[variant]}
    write_json_atomically(path, {"free_flight": flight})
    return flight


def _flap_cycle_map(variant: str):
    """(the default scenario, the handles of its diagram without a controller with Σ_Aero's `variant`, its
    flap_cycle.FlapCycleMap)."""
    from aerobat_drake.diagram import build_diagram
    from aerobat_drake.flight.flap_cycle import FlapCycleMap
    from aerobat_drake.scenario import Scenario

    scenario = Scenario()
    free = dataclasses.replace(scenario, aero=AeroConfig(**VARIANTS[variant]), control=False,
                               initial=dataclasses.replace(scenario.initial, wagner_states=[]))
    handles = build_diagram(free)
    return scenario, handles, FlapCycleMap(handles, samples=50)


def flap_cycle_model_with(variant: str, cache: Path) -> Path:
    """The flap-cycle map with Σ_Aero's `variant` linearised at its periodic flight (`free_flight_with`), as
    aerobat-trim writes the paper model's (flap_cycle.linearize with and without the servos), for the cycle
    MPC; cached in `cache`. Returns its file."""
    path = cache / f"flap_cycle_model_{variant}.json"
    if path.exists():
        return path
    from aerobat_drake.flight.flap_cycle import PeriodicFlight, linearize
    from aerobat_drake.flight.flap_cycle_model import FlapCycleModel

    f = free_flight_with(variant, cache)
    scenario, _, cycle_map = _flap_cycle_map(variant)
    flight = PeriodicFlight(state=np.asarray(f["state"]), regulator_lengths=np.asarray(f["regulator_lengths"]),
                            xi=np.asarray(f["wagner_states"]), mean_pitch=f["mean_pitch"],
                            mean_velocity=np.asarray(f["mean_velocity"]), pitch_range=tuple(f["pitch_range"]),
                            residuals=np.zeros(4), iterations=0)
    A, B_step = linearize(cycle_map, flight, servo=True)
    _, B_held = linearize(cycle_map, flight, servo=False)
    lower, upper = scenario.regulators.stroke_limits()
    FlapCycleModel(A=A, B_held=B_held, B_step=B_step, state=flight.state, lengths=np.tile(flight.regulator_lengths, 2),
                   mean_pitch=flight.mean_pitch, mean_velocity=flight.mean_velocity, period=scenario.generator.period,
                   lengths_min=lower, lengths_max=upper,
                   metadata={"generated_by": "aerobat-validate-aero --sections flight", "aero": VARIANTS[variant]}
                   ).to_json(path)
    return path


def banking_turn_with(variant: str, cache: Path, own_map: bool = False) -> dict:
    """The default 5 s banking turn with Σ_Aero's `variant`, from that variant's periodic flight
    (`free_flight_with`) with the pitch reference at its mean pitch, as the default flight holds its own.
    The cycle MPC keeps its shipped model, the paper model's flap-cycle map, or with `own_map` the
    variant's (`flap_cycle_model_with`). Its metrics (cached)."""
    path = cache / f"banking_turn_{variant}{'_own_map' if own_map else ''}.json"
    if path.exists():
        return json.loads(path.read_text())
    from aerobat_drake.diagram import build_diagram, simulate
    from aerobat_drake.outputs.metrics import run_metrics
    from aerobat_drake.scenario import InitialCondition, Scenario, reference_at_trim

    free_flight_with(variant, cache)
    trim_file = cache / f"free_flight_{variant}.json"
    scenario = dataclasses.replace(Scenario(), aero=AeroConfig(**VARIANTS[variant]),
                                   initial=InitialCondition.from_trim(trim_file), reference=reference_at_trim(trim_file))
    if own_map:
        scenario.flap_cycle_model = str(flap_cycle_model_with(variant, cache))
    handles = build_diagram(scenario)
    _, metrics = run_metrics(handles, simulate(handles))
    write_json_atomically(path, metrics)
    return metrics


def flight_comparison(variants=tuple(VARIANTS), cache: Path = Path("results/validate_aero/flight"),
                      own_map=("all",)) -> dict:
    """Per variant its periodic flight (speed, mean pitch and its swing, climb rate) and banking turn (the
    cycle MPC on the paper model's map), and for the variants `own_map` the banking turn with the MPC on
    the variant's own map ("<variant>, own map")."""
    flights = {variant: {"free_flight": free_flight_with(variant, cache), "banking_turn": banking_turn_with(variant, cache)}
               for variant in variants}
    for variant in (v for v in own_map if v in variants and v != "paper"):
        flights[f"{variant}, own map"] = {"free_flight": flights[variant]["free_flight"],
                                          "banking_turn": banking_turn_with(variant, cache, own_map=True)}
    return flights


def flight_markdown(flights: dict) -> str:
    rows = [("periodic flight: speed, m/s", lambda f, b: f"{f['speed']:.3f}"),
            ("mean pitch (nose up +), °", lambda f, b: f"{-math.degrees(f['mean_pitch']):.2f}"),
            ("pitch swing over a cycle, °", lambda f, b: f"{math.degrees(f['pitch_range'][1] - f['pitch_range'][0]):.2f}"),
            ("climb rate, m/s", lambda f, b: f"{f['climb_rate']:+.3f}"),
            ("banking turn: roll error RMS / max, 1.3–3.8 s, °",
             lambda f, b: f"{b['roll_rms_error_deg']:.2f} / {b['roll_max_abs_error_deg']:.2f}"),
            ("pitch mean ± swing, °", lambda f, b: f"{b['pitch_mean_deg']:.2f} ± {b['pitch_osc_amplitude_deg']:.2f}"),
            ("largest roll, pitch magnitude, °", lambda f, b: f"{b['max_abs_roll_deg']:.1f}, {b['max_abs_pitch_deg']:.1f}"),
            ("course change, °; altitude change, m",
             lambda f, b: f"{b['course_change_deg']:.1f}; {b['displacement_m'][2]:+.2f}"),
            ("MPC failures; regulator clamps", lambda f, b: f"{b['mpc']['failures']}; {b['regulator_clamps']}"),
            ("loop-closure gap, max, m", lambda f, b: f"{b['loop_closure_max_gap_m']:.1e}")]
    lines = ["| quantity | " + " | ".join(flights) + " |", "|---|" + "---|" * len(flights)]
    for label, cell in rows:
        lines.append(f"| {label} | " + " | ".join(cell(v["free_flight"], v["banking_turn"]) for v in flights.values()) + " |")
    return "\n".join(lines) + "\n"


def option_costs(blocks: int = 30, calls: int = 200, variants=tuple(VARIANTS)) -> dict:
    """Σ_Aero's cost per plant step on the flapping robot (16 strips, with its drag fit) for each variant, in
    one process: what its step does after each plant step (the strips' bodies' kinematics from a new plant
    state, the airflow and lag equations, the RK4 step, the loads and the held forces), timed in blocks of
    `calls` steps taken in turn for each variant (so that the machine's drift is shared), less the change
    of plant state alone. Per variant the median over blocks of the CPU and wall time per step (µs) and the
    ratio of each to the paper model's."""
    from aerobat_drake.studies.benchmark import flapping_aerobat

    setups = {}
    for variant in variants:
        simulator, aerobat, aero = flapping_aerobat(with_aero=True, aero_config=AeroConfig(**VARIANTS[variant]))
        simulator.AdvanceTo(0.01)  # (a flapping state, the kernels compiled)
        root = simulator.get_mutable_context()
        plant_context = aerobat.plant.GetMyMutableContextFromRoot(root)
        setups[variant] = (aerobat.plant, plant_context, aerobat.plant.GetPositions(plant_context), aero,
                           aero.GetMyMutableContextFromRoot(root))

    def block(variant, step: bool) -> tuple[float, float]:
        plant, plant_context, q, aero, context = setups[variant]
        wall, cpu = time.perf_counter(), time.process_time()
        for _ in range(calls):
            plant.SetPositions(plant_context, q)  # a new plant state: Σ_Aero's caches go stale
            if step:
                aero._step_lag_states(context, context.get_mutable_state())
        return (1e6 * (time.perf_counter() - wall) / calls, 1e6 * (time.process_time() - cpu) / calls)

    samples = {variant: {"wall": [], "cpu": []} for variant in variants}
    for _ in range(blocks):
        for variant in variants:
            (wall, cpu), (wall0, cpu0) = block(variant, True), block(variant, False)
            samples[variant]["wall"].append(wall - wall0)
            samples[variant]["cpu"].append(cpu - cpu0)
    out = {"calls_per_block": calls, "blocks": blocks}
    for clock in ("cpu", "wall"):
        per_step = {variant: float(np.median(samples[variant][clock])) for variant in variants}
        out[f"{clock}_us_per_step"] = per_step
        out[f"{clock}_ratio_to_paper"] = {variant: per_step[variant] / per_step["paper"] for variant in variants}
    return out
