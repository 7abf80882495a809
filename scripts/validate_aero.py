"""Σ_Aero against a panel method: the plain wing in the harness and PteraSoftware's unsteady vortex lattice.

    aerobat-validate-aero [--out results/validate_aero] [--sections panel cost flight] [--no-convergence]

Sections (default: panel):
    panel    the plain wing (AR 3.6, 2.5 m/s, 5° incidence) steady and flapping ±30° at 2 Hz, ±15° and ±30° at
             10 Hz, Σ_Aero's variants (the paper's model and its options) against PteraSoftware 5.1.0's
             unsteady ring-vortex lattice method, inviscid; and the panel method's finer run
             (aerobat_drake/studies/aero_validation.py). Writes validation.json, validation.md (a table per
             variant), lift_histories.png, and caches each panel run in panel_method/ (a rerun flies only
             Σ_Aero; an interrupted run resumes). PteraSoftware is an optional extra
             (pip install -e '.[uvlm]'): without it, panel runs not in the cache end the command with one
             line and exit status 2.
    cost     Σ_Aero's cost per plant step with each variant against the paper model's, in one process
             (cost.json).
    flight   the free robot's periodic flight and the default banking turn with each variant, the cycle MPC
             on the paper model's map (flight.json, flight.md; each flight cached in flight/).
"""

import argparse
from pathlib import Path

from aerobat_drake.io import write_json_atomically, write_with
from aerobat_drake.studies.aero_validation import (
    CASES,
    VARIANTS,
    ValidationConfig,
    flight_comparison,
    flight_markdown,
    markdown_report,
    option_costs,
    plot_report,
    validate,
)
from aerobat_drake_scripts.cli import command

SECTIONS = ("panel", "cost", "flight")


@command
def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("results/validate_aero"), help="output folder")
    parser.add_argument("--sections", nargs="+", choices=SECTIONS, default=["panel"], help="what to run")
    parser.add_argument("--cases", nargs="+", choices=[c.name for c in CASES], default=[c.name for c in CASES])
    parser.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=list(VARIANTS))
    parser.add_argument("--no-convergence", action="store_true", help="skip the panel method's finer runs")
    args = parser.parse_args(argv)
    if "paper" not in args.variants:
        parser.error("--variants must include paper (the others are compared with it)")
    if "panel" in args.sections:
        cases = [case for case in CASES if case.name in args.cases]
        report = validate(ValidationConfig(), cases, args.variants, convergence=not args.no_convergence,
                          cache=args.out / "panel_method")
        write_json_atomically(args.out / "validation.json", report)
        text = markdown_report(report)
        _write_text(args.out / "validation.md", text)
        plot_report(report, args.out / "lift_histories.png")
        print(text)
    if "cost" in args.sections:
        costs = option_costs(variants=args.variants)
        write_json_atomically(args.out / "cost.json", costs)
        for variant in args.variants:
            print(f"Σ_Aero {variant}: {costs['cpu_us_per_step'][variant]:.1f} µs of CPU per plant step, "
                  f"{costs['cpu_ratio_to_paper'][variant]:.3f} × the paper model's ({costs['wall_us_per_step'][variant]:.1f} µs "
                  f"of wall time, {costs['wall_ratio_to_paper'][variant]:.3f} ×)")
    if "flight" in args.sections:
        flights = flight_comparison(args.variants, cache=args.out / "flight")
        write_json_atomically(args.out / "flight.json", flights)
        text = flight_markdown(flights)
        _write_text(args.out / "flight.md", text)
        print(text)
    print(f"wrote {args.out}/")


def _write_text(path: Path, text: str) -> None:
    write_with(path, lambda temporary: Path(temporary).write_text(text))


if __name__ == "__main__":
    main()
