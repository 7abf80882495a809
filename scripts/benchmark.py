"""Performance benchmarks: the plant, the aerodynamics, the controller's solves and the closed loop.

    aerobat-benchmark [--repeats 3] [--quick] [--out results/benchmark.json] [--sections plant aero ...]

Writes a JSON report (`--out`) and prints it as a table of dotted keys (times in ms unless the key names
the unit): the machine; `plant.wall_per_sim_s` (the flapping plant without aerodynamics, wall s per
simulated s); `aero.forces_fresh_inputs_us` and `aero.wall_per_sim_s` (what Σ_Aero
costs and adds); the controller's solve times on recorded problems
`controller.{snopt,ipopt,dircol_baseline}.solve_ms.{p50,p95,p99,max}` and `controller.speedup_vs_dircol`;
`open_loop.wall_per_sim_s` (the banking turn's diagram without the controller); `closed_loop_5s` (the
banking turn in free flight, the cycle MPC), `closed_loop_collocation_5s` (the roll stand, the paper's
collocation controller at 200 Hz) and `closed_loop_cascade_5s` (the banking turn flown by the cascade,
scenarios/banking_turn_cascade.yaml: its `solve_ms` the inner loop's, `controllers` each loop's), each through build_diagram and simulate in its own process with the
plant alone timed in the same process: realtime factor, `overhead_vs_plant` (closed-loop over plant-alone
wall time), the solve times in the loop `solve_ms.{p50,p99,max}`, peak memory; `closed_loop_20s` (section
`memory`: a 20 s flight's peak memory, and over the 5 s flight's); `plant_step` (section `plant_step`,
not run by default: the banking turn's metrics at plant steps 1e-4, 2e-4 and 5e-4 s); `profiles` (section
`profiles`, not run by default: each fidelity profile's wall s per simulated s on the default free flight,
the roll stand and a gust flight, `profiles.fast.speedup_vs_paper` and `profiles.fast.metric_differences`
in one process, and the error-versus-speed sweep over Σ_Aero's update period and the plant's step, drawn
beside the report as <out>_error_vs_speed.png). Each figure is the median of `--repeats` runs. `--quick` is a smoke test on tiny settings (its closed loops are 20 and 80 ms).
"""

import argparse
import json
import math
from pathlib import Path

from aerobat_drake.io import write_json_atomically
from aerobat_drake.studies.benchmark import DEFAULT_SECTIONS, SECTIONS, benchmark_report, flatten_report
from aerobat_drake_scripts.cli import command


def format_table(report: dict) -> str:
    """The report as two aligned columns, key and value."""
    flat = flatten_report(report)
    width = max(len(key) for key in flat)
    lines = []
    for key, value in flat.items():
        if isinstance(value, float) and math.isfinite(value):
            text = f"{value:.4g}"
        else:
            text = json.dumps(value) if not isinstance(value, str) else value
        lines.append(f"{key:<{width}}  {text}")
    return "\n".join(lines)


@command
def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=None,
                        help="runs per figure, each figure their median (default 3; --quick: 1)")
    parser.add_argument("--quick", action="store_true", help="smoke test on tiny settings")
    parser.add_argument("--controller-ticks", type=int, default=None,
                        help="problems in the controller's recorded sequence (default 100; --quick: 3)")
    parser.add_argument("--sections", nargs="+", choices=SECTIONS, default=list(DEFAULT_SECTIONS),
                        help="parts to run (default: all but plant_step and profiles, the plant-step and fidelity studies)")
    parser.add_argument("--out", type=Path, default=Path("results/benchmark.json"), help="JSON report to write")
    args = parser.parse_args(argv)
    repeats = args.repeats if args.repeats is not None else (1 if args.quick else 3)
    if repeats < 1:
        parser.error(f"--repeats {repeats} is invalid: must be >= 1")
    report = benchmark_report(repeats=repeats, quick=args.quick, controller_ticks=args.controller_ticks,
                              sections=args.sections, progress=lambda message: print(f"... {message}", flush=True))
    write_json_atomically(args.out, report)
    if "profiles" in report:
        from aerobat_drake.outputs.plotting import plot_error_against_speed
        from aerobat_drake.studies.fidelity_study import TOLERANCES

        plot_error_against_speed(report["profiles"]["sweep"], TOLERANCES,
                                 args.out.with_name(f"{args.out.stem}_error_vs_speed.png"))
    print(format_table(report))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
