"""``walker-stability momentum``: angular momentum and ground-reaction torque over a step (thesis 5.6).

By default: the Table 5.5 walker at the eight CoM positions of Table 5.6 (figures 5.20/5.21, one runner task
each) and the human-like walker of Table 5.7 (figures 5.22/5.23). Writes to --out: ``momentum_store.jsonl``
(the runner's store: an interrupted study resumes), ``momentum.json``, ``momentum.csv`` and the figures
``fig5_20_momentum_vs_com``, ``fig5_21_momentum_vs_com_normalised``, ``fig5_22_momentum_over_step``,
``fig5_23_torque_over_step`` (.png and .pdf).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from ..runner import Task
# numpy, walker_sim.params and .runner are imported where they are used, like the studies: walker-stability
# --help then costs little more than the interpreter's start-up

from .common import pyplot, save_figure

STUDY = "momentum"
VERSION = 1


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "momentum",
        help="angular momentum and ground-reaction torque about the CoM (5.6)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    src = p.add_mutually_exclusive_group()
    src.add_argument(
        "--params", default="table5_5", help="parameter set (bundled name or YAML) of the CoM sweep (default table5_5)"
    )
    src.add_argument("--bag", help="a trial bag: its walker (trial metadata) instead of --params")
    p.add_argument(
        "--com",
        type=float,
        nargs="*",
        metavar="B_M",
        help="CoM distances b [m] to sweep (default: the set's basin_com_distances, Table 5.6; else its own b)",
    )
    p.add_argument(
        "--human",
        default="table5_7",
        help="the human-like walker of figures 5.22/5.23 (default table5_7; 'none' to skip)",
    )
    p.add_argument("--sample-rate", type=float, default=20000.0, help="samples per second over the step (Hz)")
    p.add_argument("--settle-steps", type=int, default=30, help="steps walked on the gait before sampling")
    p.add_argument("--wall-time-limit", type=float, default=120.0, help="per evaluation [s]")
    p.add_argument("-o", "--out", required=True, type=Path, help="output directory")
    p.add_argument("--scheduler", help="Dask scheduler address (tcp://host:8786); default a local process pool")
    p.add_argument("--workers", type=int, help="local pool size (default all cores; 1 = in-process)")
    p.add_argument("-q", "--quiet", dest="no_progress", action="store_true", help="no progress lines on stderr")
    p.add_argument("--no-progress", dest="no_progress", action="store_true", help=argparse.SUPPRESS)
    p.set_defaults(func=run)


def _tasks(args: argparse.Namespace) -> list[Task]:
    from walker_sim.params import basin_com_distances, load_params

    from ..runner import Task

    common = {
        "sample_rate": args.sample_rate,
        "settle_steps": args.settle_steps,
        "wall_time_limit": args.wall_time_limit,
    }
    if args.bag:
        from ..seed import seed_from_bag

        params = seed_from_bag(args.bag).params
        spec: Any = {k: v for k, v in params.to_dict().items() if k != "provenance"}
        sweep = list(args.com) if args.com else [params.com_distance]
    else:
        params = load_params(args.params)
        spec = args.params
        sweep = list(args.com) if args.com else (basin_com_distances(args.params) or [params.com_distance])
    tasks = [Task(f"com/b{b:.4f}", {"params": spec, "overrides": {"com_distance": float(b)}, **common}) for b in sweep]
    if args.human.lower() != "none":
        load_params(args.human)  # a bad name fails here, before any work
        tasks.append(Task(f"human/{Path(args.human).stem}", {"params": args.human, **common}))
    return tasks


def run(args: argparse.Namespace) -> int:
    from walker_sim.params import ParameterError

    from ..momentum.angular import evaluate_momentum
    from ..runner import StudyRunError, StudyStoreError, run_study, write_results
    from ..seed import SeedError

    try:
        tasks = _tasks(args)
        args.out.mkdir(parents=True, exist_ok=True)
        results = run_study(
            evaluate_momentum,
            tasks,
            args.out / "momentum_store.jsonl",
            scheduler=args.scheduler,
            workers=args.workers,
            progress=not args.no_progress,
            study=STUDY,
            version=VERSION,
        )
    except (StudyStoreError, SeedError, ParameterError, FileNotFoundError, ValueError) as exc:
        print(f"walker-stability momentum: {exc}", file=sys.stderr)
        return 2
    except StudyRunError as exc:
        print(f"walker-stability momentum: {exc}", file=sys.stderr)
        return 1
    write_results(
        {k: {kk: vv for kk, vv in r.items() if kk != "trace"} for k, r in results.items()},
        args.out / "momentum.json",
        args.out / "momentum.csv",
        extra={"study": STUDY, "version": VERSION},
    )
    write_figures(results, args.out)
    for key, r in results.items():
        if r.get("outcome") == "ok":
            print(
                f"{key}: b/l={r['com_fraction']:.3f} mean|H|={r['mean_abs_angular_momentum']:.4f} kg m^2/s "
                f"max|H|={r['max_abs_angular_momentum']:.4f} (norm {r['max_abs_angular_momentum_norm']:.4f}) "
                f"mean|tau|={r['mean_abs_torque']:.3f} N m max|tau|={r['max_abs_torque']:.3f} "
                f"(norm {r['max_abs_torque_norm']:.4f})"
            )
        else:
            print(f"{key}: {r.get('outcome')}: {r.get('error', '')}")
    return 0


def write_figures(results: Mapping[str, Mapping[str, Any]], out: Path) -> list[Path]:
    """Figures 5.20-5.23 as PNG and PDF (matplotlib Agg); returns the files written."""
    plt = pyplot()

    written: list[Path] = []

    def save(fig: Any, stem: str) -> None:
        written.extend(save_figure(fig, out, stem, dpi=120))

    sweep = sorted(
        (r for k, r in results.items() if k.startswith("com/") and r.get("outcome") == "ok"),
        key=lambda r: r["com_fraction"],
    )
    if sweep:
        frac = [100 * r["com_fraction"] for r in sweep]
        for stem, suffix, units in (
            ("fig5_20_momentum_vs_com", "", ("kg m$^2$/s", "N m")),
            ("fig5_21_momentum_vs_com_normalised", "_norm", ("-", "-")),
        ):
            fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
            for ax, qty, unit, title in (
                (axes[0], "angular_momentum", units[0], "angular momentum about the CoM"),
                (axes[1], "torque", units[1], "ground-reaction torque about the CoM"),
            ):
                ax.plot(frac, [r[f"mean_abs_{qty}{suffix}"] for r in sweep], "o-", label="mean |.| (5.4)")
                ax.plot(frac, [r[f"max_abs_{qty}{suffix}"] for r in sweep], "s--", label="max |.|")
                ax.set_xlabel("CoM b/l [%]")
                ax.set_ylabel(f"[{unit}]")
                ax.set_title(title + (" (normalised)" if suffix else ""), fontsize=9)
                ax.grid(True, alpha=0.3)
                ax.legend(fontsize=8)
            fig.tight_layout()
            save(fig, stem)
    human = [r for k, r in results.items() if k.startswith("human/") and r.get("outcome") == "ok"]
    if human:
        r = human[0]
        tr = r["trace"]
        h_scale = r["max_abs_angular_momentum"] / r["max_abs_angular_momentum_norm"]
        tau_scale = r["max_abs_torque"] / r["max_abs_torque_norm"]
        for stem, qty, scale, label in (
            ("fig5_22_momentum_over_step", "angular_momentum", h_scale, "H / (l (2m+M) v_hip)"),
            ("fig5_23_torque_over_step", "torque", tau_scale, "tau / (l (2m+M) g)"),
        ):
            fig, ax = plt.subplots(figsize=(6, 3.6))
            ax.plot(tr["t"], [v / scale for v in tr[qty]])
            ax.set_xlabel("time from heel strike [s]")
            ax.set_ylabel(label)
            ax.set_title(
                f"human-like walker (Table 5.7), one step: max |.| = {r[f'max_abs_{qty}_norm']:.3f}", fontsize=9
            )
            ax.grid(True, alpha=0.3)
            fig.tight_layout()
            save(fig, stem)
    return written
