"""``walker-stability measured``: data-driven stability of measured trials (no model needed).

From trial bags (--bag, one evaluation per bag) or from simulated disturbed trials of a parameter set
(--params: --trials trials, each kicked at every heel strike, read through the sensor model with noise and
written to a bag under --out/bags first, then analysed from the bag). Per trial: step-to-step variability,
the maximum Floquet multiplier from mid-swing return maps, Rosenstein's maximum finite-time Lyapunov exponent
of alpha(t); for simulated trials (or --model-reference with a bag) the model-based values and whether they
agree within the stated tolerances. Writes ``measured_store.jsonl`` (resumable), ``measured.json``,
``measured.csv`` and per trial ``<trial>_return_map``, ``<trial>_rosenstein``, ``<trial>_steps`` (.png/.pdf).
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from ..runner import Task
# numpy, walker_sim.params and .runner are imported where they are used, like the studies: walker-stability
# --help then costs little more than the interpreter's start-up

from .common import pyplot, save_figure

STUDY = "measured"
VERSION = 1


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "measured",
        help="data-driven stability of measured trials (return maps, Rosenstein)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--bag", nargs="+", type=Path, help="trial bag(s), one evaluation each")
    src.add_argument("--params", help="simulate disturbed trials of this parameter set (name or YAML)")
    p.add_argument("--trials", type=int, default=2, help="--params: number of simulated trials (seeds 0..n-1)")
    p.add_argument("--steps", type=int, default=300, help="--params: steps per simulated trial")
    p.add_argument(
        "--kick-std",
        type=float,
        default=0.01,
        help="--params: relative velocity kick at each heel strike (std, default 0.01)",
    )
    p.add_argument("--sample-rate", type=float, default=1000.0, help="--params: sensor sample rate (Hz)")
    p.add_argument(
        "--model-reference",
        action="store_true",
        help="--bag: also compute the model's Floquet multipliers from the bag's walker",
    )
    p.add_argument("-o", "--out", required=True, type=Path, help="output directory")
    p.add_argument("--scheduler", help="Dask scheduler address (tcp://host:8786); default a local process pool")
    p.add_argument("--workers", type=int, help="local pool size (default all cores; 1 = in-process)")
    p.add_argument("-q", "--quiet", dest="no_progress", action="store_true", help="no progress lines on stderr")
    p.add_argument("--no-progress", dest="no_progress", action="store_true", help=argparse.SUPPRESS)
    p.set_defaults(func=run)


def _key(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "trial"


def _tasks(args: argparse.Namespace) -> list[Task]:
    from walker_sim.params import load_params

    from ..runner import Task

    if args.bag:
        missing = [str(b) for b in args.bag if not b.exists()]
        if missing:
            raise FileNotFoundError(f"no such bag: {', '.join(missing)}")
        return [
            Task(
                f"bag/{_key(b.resolve().name)}-{i}",
                {"bag": str(b.resolve()), "model_reference": bool(args.model_reference)},
            )
            for i, b in enumerate(args.bag)
        ]
    load_params(args.params)  # a bad name fails here, before any work
    if args.trials < 1 or args.steps < 20:
        raise ValueError("--trials must be >= 1 and --steps >= 20")
    bags = (args.out / "bags").resolve()
    return [
        Task(
            f"sim/{_key(Path(args.params).stem)}/seed{s}",
            {
                "params": args.params,
                "bag": str(bags / f"{_key(Path(args.params).stem)}_seed{s}"),
                "steps": args.steps,
                "kick_std": args.kick_std,
                "seed": s,
                "sample_rate": args.sample_rate,
            },
        )
        for s in range(args.trials)
    ]


def run(args: argparse.Namespace) -> int:
    from walker_sim.params import ParameterError

    from ..measured import evaluate_measured
    from ..runner import StudyRunError, StudyStoreError, run_study, write_results

    try:
        tasks = _tasks(args)
        args.out.mkdir(parents=True, exist_ok=True)
        results = run_study(
            evaluate_measured,
            tasks,
            args.out / "measured_store.jsonl",
            scheduler=args.scheduler,
            workers=args.workers,
            progress=not args.no_progress,
            study=STUDY,
            version=VERSION,
        )
    except (StudyStoreError, ParameterError, FileNotFoundError, ValueError) as exc:
        print(f"walker-stability measured: {exc}", file=sys.stderr)
        return 2
    except StudyRunError as exc:
        print(f"walker-stability measured: {exc}", file=sys.stderr)
        return 1
    bulky = ("section_states", "section_direction")
    slim = {k: {kk: vv for kk, vv in r.items() if kk not in bulky} for k, r in results.items()}
    for r in slim.values():
        if "rosenstein" in r:
            r["rosenstein"] = {
                k: v for k, v in r["rosenstein"].items() if k not in ("divergence_time_s", "mean_log_divergence")
            }
    write_results(
        slim, args.out / "measured.json", args.out / "measured.csv", extra={"study": STUDY, "version": VERSION}
    )
    write_figures(results, args.out)
    for key, r in results.items():
        if r.get("outcome") != "ok":
            print(f"{key}: {r.get('outcome')}: {r.get('error', '')}")
            continue
        v, m = r["variability"], r.get("model", {})
        line = (
            f"{key}: {v['n_steps']} steps, period {v['step_period_mean_s']:.4f} s cv {v['step_period_cv']:.4f}; "
            f"max multiplier (return map) {r['return_map']['max_multiplier']:.3f}; "
            f"Rosenstein {r['rosenstein']['lyapunov_per_s']:.3f} 1/s"
        )
        if "max_floquet_multiplier" in m:
            line += f"; model multiplier {m['max_floquet_multiplier']:.3f}"
        agree = r.get("agreement")
        if agree:
            oks = {k: v for k, v in agree.items() if k.endswith("_ok")}
            line += f"; agreement {' '.join(f'{k[:-3]}={v}' for k, v in oks.items())}"
        print(line)
    return 0


def write_figures(results: Mapping[str, Mapping[str, Any]], out: Path) -> list[Path]:
    """Per trial: the stride return map of phi and |alpha'|, the Rosenstein divergence curve, the step periods."""
    plt = pyplot()
    import numpy as np

    written: list[Path] = []

    def save(fig: Any, stem: str) -> None:
        written.extend(save_figure(fig, out, stem, dpi=110))

    for key, r in results.items():
        if r.get("outcome") != "ok":
            continue
        stem = _key(key.split("/", 1)[-1])
        states = np.array(r["section_states"])
        direction = np.array(r["section_direction"])
        fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
        for ax, col, label in ((axes[0], 0, "phi at mid-swing [rad]"), (axes[1], 1, "|alpha'| at mid-swing [rad/s]")):
            for d, name in ((1, "leg 1 swinging"), (-1, "leg 1 in stance")):
                s = states[direction == d, col]
                ax.plot(s[:-1], s[1:], ".", ms=3, label=name)
            ax.set_xlabel(f"{label}, stride k")
            ax.set_ylabel("stride k+1")
            ax.legend(fontsize=7)
            ax.grid(True, alpha=0.3)
        fig.suptitle(f"{key}: return map, max multiplier {r['return_map']['max_multiplier']:.3f}", fontsize=9)
        fig.tight_layout()
        save(fig, f"{stem}_return_map")
        ros = r["rosenstein"]
        fig, ax = plt.subplots(figsize=(6, 3.6))
        ax.plot(ros["divergence_time_s"], ros["mean_log_divergence"])
        ax.set_xlabel("time [s]")
        ax.set_ylabel("<ln divergence>")
        ax.set_title(f"Rosenstein: {ros['lyapunov_per_s']:.3f} 1/s", fontsize=9)
        ax.grid(True, alpha=0.3)
        fig.tight_layout()
        save(fig, f"{stem}_rosenstein")
        v = r["variability"]
        fig, ax = plt.subplots(figsize=(6, 3.6))
        ax.bar(["period", "length", "hip velocity"], [v["step_period_cv"], v["step_length_cv"], v["hip_velocity_cv"]])
        ax.set_ylabel("coefficient of variation [-]")
        ax.set_title(f"{key}: step-to-step variability over {v['n_steps']} steps", fontsize=9)
        fig.tight_layout()
        save(fig, f"{stem}_steps")
    return written
