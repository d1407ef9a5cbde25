"""``walker-identify``: fit the walker model's contact and friction parameters to recorded trial bags.

Each bag's walking run is cut into steps; every step is simulated from its own free initial state (multiple
shooting, the segments tied by continuity) and the free parameters are fitted to the encoder angles, the
accelerometer (away from the impacts) and the heel-strike times with scipy.optimize.least_squares (bounds,
log-scaled parameters). Per bag it prints the estimates with 95 % intervals (Jacobian; profile likelihood for
--profile), the correlation matrix, a verdict per parameter ("identified" / "not identifiable from these
trials" and why), the residuals per channel and the fitted model's gait (T, L, v) against the measured one,
and writes into --out/<trial>/:

  identified_params.yaml   ros__parameters for `walker-sim --ros-args --params-file ...`
  identification.json      the record (walker_identification/1)
  fit_kinematics.png       measured vs fitted alpha, its rate and acceleration (Fig. 5.5) and the residuals

A fit that does not converge says so, exits 1 and writes none of these. Bad input (no encoder data, a fall,
fewer than 3 steps, no walking) exits 2 naming the reason; Ctrl-C stops cleanly (exit 130). Several bags are
fitted independently on a local process pool (--workers) or a Dask cluster (--scheduler), resumable from
--out/identify_store.jsonl.

Parameters (--free, comma-separated): kd ks mu_s mu_k gamma (the default) and sigma0 sigma1 vs b rg m M rho,
or any walker_sim field name (contact_damping, ...).
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from walker_sim.longrun import INTERRUPTED, bounded_float, run_cli, warn_renamed

PROG = "walker-identify"
STUDY = "identify"
VERSION = 1


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bags", nargs="+", type=Path, help="trial bag(s) (rig or simulator recordings)")
    p.add_argument("-o", "--out", required=True, type=Path, help="output directory (one folder per trial)")
    p.add_argument(
        "--params",
        help="parameter set the fit starts from and holds the fixed parameters of "
        "(name or YAML; default: each bag's own walker_params)",
    )
    p.add_argument("--free", default="kd,ks,mu_s,mu_k,gamma", help="parameters to fit (default %(default)s)")
    p.add_argument(
        "--duration",
        type=bounded_float(0.0, 1e5, "s", low_open=False),
        default=20.0,
        help="s of walking used from the start of the run (0: all; default %(default)s)",
    )
    p.add_argument(
        "--skip-steps",
        type=int,
        default=1,
        help="steps left out at the start of the run (default 1: the first starts at the release)",
    )
    p.add_argument(
        "--profile",
        default="kd,gamma",
        help="parameters to profile (comma-separated, 'all' or 'none'; default %(default)s, "
        "those of them that are free)",
    )
    p.add_argument("--no-accelerometer", action="store_true", help="fit the encoders and heel strikes only")
    p.add_argument("--no-heel-strikes", action="store_true", help="leave the heel-strike times out of the fit")
    p.add_argument(
        "--strike-sigma",
        type=bounded_float(0.0, 1.0, "s"),
        default=1e-3,
        help="standard error of a measured heel-strike time, s (default %(default)s)",
    )
    p.add_argument(
        "--encoder-midpoint",
        choices=("auto", "on", "off"),
        default="auto",
        help="add half an encoder count (counters floor the angle; auto: on for rig bags)",
    )
    p.add_argument(
        "--node-offset",
        type=bounded_float(0.0, 0.9, low_open=False),
        default=0.2,
        help="where a segment starts after its heel strike, x the step period (0: at the heel strike; "
        "default %(default)s)",
    )
    p.add_argument(
        "--rtol",
        type=bounded_float(0.0, 1e-3),
        default=1e-8,
        help="relative tolerance of the segments' integration (default %(default)s)",
    )
    p.add_argument("--max-nfev", type=int, default=40, help="least-squares evaluations (default %(default)s)")
    p.add_argument("--no-gait", action="store_true", help="do not simulate the fitted model's settled gait")
    p.add_argument("--no-figure", action="store_true", help="no fit_kinematics.png")
    p.add_argument("--workers", type=int, help="several bags: local pool size (default all cores; 1 = in-process)")
    p.add_argument("--scheduler", help="several bags: Dask scheduler address (tcp://host:8786)")
    p.add_argument("-q", "--quiet", dest="no_progress", action="store_true", help="no progress lines on stderr")
    p.add_argument("--no-progress", dest="no_progress", action="store_true", help=argparse.SUPPRESS)
    return p


def _key(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "trial"


def _settings(args: argparse.Namespace) -> Any:
    from walker_sim.params import load_params

    from .data import DataSettings
    from .fit import FitSettings
    from .parameters import resolve_names
    from .study import StudySettings

    free = resolve_names(args.free.split(","))
    prof = args.profile.strip().lower()
    profile: tuple[str, ...] = (
        ()
        if prof in ("", "none")
        else ("all",)
        if prof == "all"
        else tuple(n for n in resolve_names(args.profile.split(",")) if n in free)
    )
    if args.params:
        load_params(args.params)  # a bad name fails here, before any work
    if args.max_nfev < 1 or args.skip_steps < 0:
        raise ValueError("--max-nfev must be >= 1 and --skip-steps >= 0")
    return StudySettings(
        free=free,
        start=args.params,
        accelerometer=not args.no_accelerometer,
        heel_strikes=not args.no_heel_strikes,
        strike_sigma=args.strike_sigma,
        rtol=args.rtol,
        profile=profile,
        gait=not args.no_gait,
        data=DataSettings(
            duration=args.duration,
            skip_steps=args.skip_steps,
            encoder_midpoint=args.encoder_midpoint,
            node_offset=args.node_offset,
        ),
        fit=FitSettings(max_nfev=args.max_nfev),
    )


def _report(record: dict, trace: Any, args: argparse.Namespace, command: str, used: set[str]) -> bool:
    """Print one fit; write its files when it converged (into a folder named after the trial, made unique
    among ``used``). True when it converged."""
    from .outputs import summary_lines, write_outputs

    for line in summary_lines(record):
        print(line)
    if not record["converged"] or record.get("fitted_params") is None:
        print(
            f"{PROG}: the fit of {record['trial']} did not converge ({record['message']}); nothing written for it",
            file=sys.stderr,
        )
        return False
    record = dict(record, command=command)
    folder = _key(record["trial"])
    k = 2
    while folder in used:
        folder, k = f"{_key(record['trial'])}_{k}", k + 1
    used.add(folder)
    paths = write_outputs(record, trace, args.out / folder, figure=not args.no_figure)
    print("  wrote " + ", ".join(str(p) for p in paths))
    return True


def _body(args: argparse.Namespace, stop: Any) -> int:
    from walker_sim.errors import WalkerError

    from .data import IdentificationInputError
    from .fit import FitInterrupted
    from .study import bags_payloads, evaluate, identify

    command = " ".join([PROG] + sys.argv[1:])
    try:
        settings = _settings(args)
        missing = [str(b) for b in args.bags if not b.exists()]
        if missing:
            raise IdentificationInputError(f"no such bag: {', '.join(missing)}")
    except (WalkerError, ValueError) as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 2
    progress = None if args.no_progress else (lambda msg: print(f"{PROG}: {msg}", file=sys.stderr, flush=True))
    if len(args.bags) == 1:
        try:
            result = identify(args.bags[0], settings, progress=progress, stop=stop)
        except IdentificationInputError as exc:
            print(f"{PROG}: {exc}", file=sys.stderr)
            return 2
        except FitInterrupted:
            print(f"{PROG}: interrupted (Ctrl-C) during the fit; nothing written", file=sys.stderr)
            return INTERRUPTED
        return 0 if _report(result.to_dict(), result.trace, args, command, set()) else 1
    from walker_analysis.stability.runner import Task, run_study

    tasks = [
        Task(f"bag/{_key(b.resolve().name)}-{i}", payload)
        for i, (b, payload) in enumerate(zip(args.bags, bags_payloads([str(b.resolve()) for b in args.bags], settings)))
    ]
    args.out.mkdir(parents=True, exist_ok=True)
    try:
        results = run_study(
            evaluate,
            tasks,
            args.out / "identify_store.jsonl",
            scheduler=args.scheduler,
            workers=args.workers,
            progress=not args.no_progress,
            study=STUDY,
            version=VERSION,
        )
    except WalkerError as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 2
    code = 0
    used: set[str] = set()
    for task in tasks:
        rec = results.get(task.key, {})
        if rec.get("outcome") == "refused":
            print(f"{PROG}: {rec['error']}", file=sys.stderr)
            code = max(code, 2)
            continue
        if rec.get("outcome") == "error":
            print(f"{PROG}: {task.payload['bag']}: {rec.get('error')}", file=sys.stderr)
            code = max(code, 1)
            continue
        trace = rec.pop("trace", None)
        if not _report(rec, trace, args, command, used):
            code = max(code, 1)
    return code


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    warn_renamed("walker-identify", sys.argv[1:] if argv is None else list(argv), {"--no-progress": "-q/--quiet"})
    # one bag: the fit polls Ctrl-C between evaluations; several: the study runner stops at the first Ctrl-C
    # (its finished fits are in the store)
    return run_cli(PROG, lambda stop: _body(args, stop), polls=len(args.bags) == 1)


if __name__ == "__main__":
    sys.exit(main())
