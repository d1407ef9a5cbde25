"""``walker-postprocess``: post-processing of trial bags (thesis 3.6) and model validation (5.4).

    walker-postprocess process BAG... --out DIR [--selection FILE]
    walker-postprocess validate BAG... --out DIR [--selection FILE] [--impact-variant thesis|derived|printed]
    walker-postprocess report BAG... --out DIR [--selection FILE] [--stability]

Exit status: 0 every trial processed in full; 1 some trials skipped (a bag that cannot be read, a trial without
usable runs; reported, the others are saved with trials.csv and selection.yaml) or read from a damaged bag
(processed without the damaged spans, each listed: file, bytes, topics, time span, messages lost); 2 no trial
usable or bad arguments.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from walker_sim.longrun import Interrupt, run_cli
from walker_sim.names import IMPACT_VARIANTS

if TYPE_CHECKING:
    from .batch import BatchResult
# the processing modules (scipy, numba, matplotlib) are imported where they are used: building the
# parser stays cheap (walker-postprocess --help)


def _progress(quiet: bool):
    start = time.monotonic()

    def report(text: str) -> None:
        if not quiet:
            print(f"[{time.monotonic() - start:6.1f} s] {text}", file=sys.stderr, flush=True)

    return report


def _table(batch: BatchResult) -> str:
    from .tables import trial_summary

    lines = [
        f"{'trial':8s} {'b/l':>6s} {'runs':>4s} {'steps':>5s} {'period [s]':>17s} {'length [m]':>17s} "
        f"{'v_hip [m/s]':>17s}",
        f"{'':8s} {'':6s} {'':4s} {'':5s} {'mean (steps std)':>17s} {'mean (steps std)':>17s} "
        f"{'mean (steps std)':>17s}",
    ]
    for r in batch.results:
        s = trial_summary(r)

        def cell(m: str, s: dict = s) -> str:
            std = s[m + "_steps_std"]
            return f"{s[m]:.4f} ({std:.4f})" if math.isfinite(std) else f"{s[m]:.4f} (-)"

        lines.append(
            f"{r.name:8s} {s['b_over_l']:6.3f} {s['runs']:4d} {s['steps']:5d} {cell('step_period'):>17s} "
            f"{cell('step_length'):>17s} {cell('hip_velocity'):>17s}"
        )
    for name, message in batch.failures:
        lines.append(f"{name:8s} SKIPPED: {message}")
    for name, message in batch.damaged:
        lines.append(f"{name:8s} DAMAGED: {message}")
    return "\n".join(lines)


def _status(batch: BatchResult) -> int:
    if not batch.results:
        return 2
    return 1 if batch.failures or batch.damaged else 0


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("bags", nargs="+", type=Path, help="trial bags (directories, .mcap or .db3 files)")
    p.add_argument("--out", "-o", type=Path, required=True, help="output directory (created)")
    p.add_argument(
        "--selection",
        type=Path,
        default=None,
        help="selection file (YAML/JSON) overriding the automatic runs / dropped steps; "
        "DIR/selection.yaml of a previous run is one",
    )
    p.add_argument(
        "--settle-tolerance",
        type=float,
        default=None,  # None: SettlingRule's
        help="settling rule: largest step-to-step change of period and length, fraction (default 0.01)",
    )
    p.add_argument(
        "--min-drop",
        type=int,
        default=None,
        help="steps always dropped at each end of a run (default 2, as the thesis)",
    )
    p.add_argument("--quiet", "-q", action="store_true", help="no progress on stderr")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="walker-postprocess", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    pr = sub.add_parser("process", help="post-process trial bags: runs, steps, summary (thesis 3.6)")
    _common(pr)
    pr.add_argument("--no-figures", action="store_true", help="tables only")
    va = sub.add_parser("validate", help="trials vs both models: figures 5.4, 5.5, 3.5, relative errors (5.4)")
    _common(va)
    va.add_argument(
        "--impact-variant",
        default="thesis",
        choices=IMPACT_VARIANTS,
        help="impact map of the impact model (default thesis: point-mass legs in the impact, docs/physics.md)",
    )
    va.add_argument("--kinematics-trial", default=None, help="trial label for figures 5.5/3.5 (default L#4)")
    rp = sub.add_parser("report", help="one self-contained HTML page per trial and index.html (report.py)")
    _common(rp)
    rp.add_argument("--impact-variant", default="thesis", choices=IMPACT_VARIANTS)
    rp.add_argument(
        "--stability",
        action="store_true",
        help="add the limit cycle's multipliers and the data-driven stability of each trial",
    )
    rp.add_argument(
        "--fit",
        nargs="+",
        type=Path,
        default=[],
        help="walker-identify results (identification.json or its folder): a section on the fit in the trial's page",
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    # Ctrl-C: `process` finishes the trial at hand and writes the tables of those done; the others stop at once
    return run_cli(
        f"walker-postprocess {args.command}",
        lambda interrupt: _checked(args, interrupt),
        polls=args.command == "process",
    )


def _checked(args: argparse.Namespace, interrupt: Interrupt) -> int:
    from walker_sim.errors import WalkerError

    try:
        return _main(args, interrupt)
    except WalkerError as exc:  # any package's refusal: one line, exit 2
        print(f"walker-postprocess {args.command}: error: {exc}", file=sys.stderr)
        return 2


def _main(args: argparse.Namespace, interrupt: Interrupt) -> int:
    from .sections import SectionCriteria
    from .selection import SelectionError, load_selection
    from .settling import SettlingRule
    from .tables import trial_summary

    if args.settle_tolerance is None:
        args.settle_tolerance = SettlingRule.tolerance
    if args.min_drop is None:
        args.min_drop = SettlingRule.min_drop
    if not (0 < args.settle_tolerance < 1) or args.min_drop < 0:
        print("walker-postprocess: error: --settle-tolerance must be in (0, 1) and --min-drop >= 0", file=sys.stderr)
        return 2
    try:
        selections = load_selection(args.selection) if args.selection else {}
    except SelectionError as exc:
        print(f"walker-postprocess: error: {exc}", file=sys.stderr)
        return 2
    rule = SettlingRule(args.min_drop, args.settle_tolerance)
    progress = _progress(args.quiet)
    if args.command == "process":
        from .batch import process_batch

        batch = process_batch(
            args.bags,
            args.out,
            selections,
            rule=rule,
            criteria=SectionCriteria(),
            progress=progress,
            figures=not args.no_figures,
            stop=interrupt,
        )
        print(_table(batch))
        print(
            f"outputs in {args.out}/ (trials.csv, selection.yaml, <trial>/steps.csv, sections.csv, summary.*, "
            f"kinematics.csv, selection.png)"
        )
        return _status(batch)
    if args.command == "report":
        from .report import read_fit, write_reports

        try:
            fits = [read_fit(p) for p in args.fit]
        except ValueError as exc:
            print(f"walker-postprocess: {exc}", file=sys.stderr)
            return 2
        pages = write_reports(
            args.bags,
            args.out,
            selections,
            stability=args.stability,
            rule=rule,
            impact_variant=args.impact_variant,
            progress=progress,
            fits=fits,
        )
        for t in pages.trials:
            print(f"{t.name}: {t.page}" if t.page else f"{t.name}: SKIPPED: {t.problem}")
            if t.page and t.damaged:
                print(f"{t.name}: DAMAGED: {t.damaged}")
        print(f"index: {pages.index}")
        return 2 if not pages.pages else (1 if len(pages.pages) < len(pages.trials) else 0)
    from .validation import run_validation

    report = run_validation(
        args.bags,
        args.out,
        selections,
        impact_variant=args.impact_variant,
        kinematics_trial=args.kinematics_trial,
        rule=rule,
        progress=progress,
    )
    print(_table(report.batch))
    if report.gaits:
        print("\nrelative error of the models (model - experiment) / experiment, %:")
        print(f"{'trial':8s} {'model':9s} {'period':>8s} {'length':>8s} {'v_hip':>8s}")
        for r in report.batch.results:
            s = trial_summary(r)
            for name, g in report.gaits.get(r.name, {}).items():
                errs = [100 * (g[m] - s[m]) / s[m] for m in ("step_period", "step_length", "hip_velocity")]
                print(f"{r.name:8s} {name:9s} " + " ".join(f"{e:8.2f}" for e in errs))
        print(f"figures 5.4, 5.5 (trial {report.kinematics_trial}), 3.5 and their CSV in {args.out}/")
    return _status(report.batch)


if __name__ == "__main__":
    sys.exit(main())
