"""``walker-stability basin`` and ``walker-stability sweep``: basins of attraction (thesis 4.3, 5.5.2).

``basin``: one point of interest at one CoM position by the BoA edge algorithm; ``--grid N`` also runs an
N x N grid search over the edge's bounding box (figure 5.8) and reports how far the two agree. ``sweep``:
the POIs x CoM positions of Table 5.6 (one runner task per basin, stored as each finishes so an interrupted
sweep resumes), figures 5.9-5.16 and the areas of figures 5.18/5.19 (only |angle offset| < pi/2, as 5.5.2).
Writes to --out: ``basin_store.jsonl`` (sweep), ``basin*.json``, ``basin*.csv`` and figures (.png, .pdf).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from walker_sim.params import WalkerParams

    from ..basin import poi as P
# numpy, walker_sim.params, the basin study (matplotlib; the physics core: numba) and the runner are imported
# where they are used: building the walker-stability parser must stay cheap

from walker_sim.longrun import INTERRUPTED

from .common import pyplot, resume_command, save_figure

# ---------------------------------------------------------------------------------------------------------
# command line


def _common(p: argparse.ArgumentParser) -> None:
    src = p.add_mutually_exclusive_group()
    src.add_argument("--params", default="table5_5", help="parameter set (bundled name or YAML; default table5_5)")
    src.add_argument("--bag", help="a trial bag: its walker (trial metadata) instead of --params")
    p.add_argument(
        "--resolution",
        type=float,
        default=1e-2,
        help="relative angular error of the edge search (thesis: 1e-2 test curve, 1e-4 figure 5.8)",
    )
    p.add_argument(
        "--arm-radius",
        type=float,
        default=0.15,
        help="search arm radius, in units of the first edge distances (default 0.15)",
    )
    p.add_argument("--max-evaluations", type=int, default=25000, help="per basin (default 25000)")
    p.add_argument("--max-points", type=int, default=6500, help="edge points per basin (default 6500)")
    p.add_argument("--tolerance", type=float, default=1e-3, help="on the Poincare section (5.5.2: 1e-3)")
    p.add_argument(
        "--max-steps", type=int, default=200, help="steps before a non-converged point is unstable (default 200)"
    )
    p.add_argument("--eval-wall-time", type=float, default=10.0, help="wall-time limit of one evaluation [s]")
    p.add_argument(
        "--eval-sim-time", type=float, default=200.0, help="simulated-time limit of one evaluation [s] (default 200)"
    )
    p.add_argument("--wall-time-limit", type=float, default=1800.0, help="per basin [s]")
    p.add_argument("-o", "--out", required=True, type=Path, help="output directory")


def register(subparsers: Any) -> None:
    b = subparsers.add_parser(
        "basin",
        help="basin of attraction at one POI and CoM (4.3, figure 5.8)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _common(b)
    b.add_argument("--poi", type=int, default=1, help="point of interest 1..8 (Table 4.1; default 1)")
    b.add_argument("--com", type=float, help="CoM distance b [m] (default: the parameter set's)")
    b.add_argument("--grid", type=int, metavar="N", help="also an N x N grid search over the edge's bounding box")
    b.add_argument(
        "--resume",
        action="store_true",
        help="continue an interrupted trace from --out/basin_journal.jsonl (its verdicts replayed)",
    )
    b.set_defaults(func=run_basin)
    s = subparsers.add_parser(
        "sweep",
        help="basins at the 8 POIs x CoM positions of Table 5.6 (5.5.2)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _common(s)
    s.add_argument("--poi", type=int, nargs="*", help="points of interest (default 1..8)")
    s.add_argument("--com", type=float, nargs="*", metavar="B_M", help="CoM distances b [m] (default Table 5.6)")
    s.add_argument("--scheduler", help="Dask scheduler address (tcp://host:8786); default a local process pool")
    s.add_argument("--workers", type=int, help="local pool size (default all cores; 1 = in-process)")
    s.add_argument("-q", "--quiet", dest="no_progress", action="store_true", help="no progress lines on stderr")
    s.add_argument("--no-progress", dest="no_progress", action="store_true", help=argparse.SUPPRESS)
    s.set_defaults(func=run_sweep)


def _params_spec(args: argparse.Namespace) -> tuple[Any, WalkerParams]:
    from walker_sim.params import load_params

    if args.bag:
        from ..seed import seed_from_bag

        params = seed_from_bag(args.bag).params
        return {k: v for k, v in params.to_dict().items() if k != "provenance"}, params
    return args.params, load_params(args.params)


def _limits(args: argparse.Namespace) -> P.EvaluationLimits:
    from ..basin import poi as P

    return P.EvaluationLimits(
        tolerance=args.tolerance, max_steps=args.max_steps, sim_time=args.eval_sim_time, wall_time=args.eval_wall_time
    )


def _payload(args: argparse.Namespace, spec: Any, com: float, poi: int) -> dict[str, Any]:
    from ..basin.study import basin_payload

    return basin_payload(
        spec,
        com,
        poi,
        resolution=args.resolution,
        arm_radius=args.arm_radius,
        max_evaluations=args.max_evaluations,
        wall_time_limit=args.wall_time_limit,
        limits=_limits(args),
        max_points=args.max_points,
    )


def _summary(key: str, r: Mapping[str, Any]) -> str:
    if r.get("outcome") in ("ok", "edge_open"):
        return (
            f"{key}: {r['outcome']} b/l={r['com_fraction']:.3f} evaluations={r['evaluations']} "
            f"points={r['edge_points']} area={r['area']:.4g} area(|dtheta|<pi/2)={r['area_half_pi']:.4g} "
            f"rad^2/s wall={r['wall_s']:.1f} s {r.get('message', '')}"
        )
    return f"{key}: {r.get('outcome')}: {r.get('error', '')}"


def run_basin(args: argparse.Namespace) -> int:
    import numpy as np

    from walker_sim.params import ParameterError

    from ..basin import poi as P
    from ..basin.study import STUDY, VERSION, evaluate_basin, run_grid
    from ..runner import write_results

    try:
        spec, params = _params_spec(args)
        com = params.com_distance if args.com is None else args.com
        P.point_of_interest(args.poi)
        payload = _payload(args, spec, com, args.poi)
    except (P.POIError, ParameterError, FileNotFoundError, ValueError) as exc:
        print(f"walker-stability basin: {exc}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    journal = args.out / "basin_journal.jsonl"
    if not args.resume and journal.exists():
        journal.unlink()
    print(
        f"tracing the basin of POI {args.poi} at b = {com:.4f} m; Ctrl-C keeps the verdicts in {journal}",
        file=sys.stderr,
        flush=True,
    )
    try:
        result = evaluate_basin(payload, journal)
    except KeyboardInterrupt:
        kept = (
            f"the verdicts so far are in {journal}"
            if journal.is_file()
            else "before the first evaluation (nothing to keep)"
        )
        print(
            f"walker-stability basin: interrupted; {kept}; continue with:\n  {resume_command('basin')}", file=sys.stderr
        )
        return INTERRUPTED
    journal.unlink(missing_ok=True)
    print(_summary(f"poi{args.poi}/b{com:.4f}", result))
    grid = None
    if args.grid and result.get("outcome") == "ok":
        grid = run_grid(
            payload, np.array(result["edge"]), args.grid, progress=None if args.no_progress else _grid_progress
        )
        result["grid"] = grid
        print(
            f"grid {args.grid}x{args.grid}: {grid['evaluations']} evaluations (edge: {result['evaluations']}), "
            f"{grid['wall_s']:.1f} s (edge: {result['wall_s']:.1f} s); agrees with the edge on "
            f"{100 * grid['agreement']:.2f} % of the points"
        )
    write_results(
        {f"poi{args.poi}/b{com:.4f}": result},
        args.out / "basin.json",
        args.out / "basin.csv",
        extra={"study": STUDY, "version": VERSION, "payload": payload},
    )
    if result.get("outcome") in ("ok", "edge_open"):
        write_basin_figure(result, args.out / f"basin_poi{args.poi}", grid)
    return 0 if result.get("outcome") == "ok" else 1


def _grid_progress(done: int, total: int) -> None:
    print(f"grid: {done}/{total}", file=sys.stderr, flush=True)


def sweep_tasks(spec: Any, coms: list[float], pois: list[int], args: argparse.Namespace) -> list:
    from ..runner import Task

    return [Task(f"poi{k}/b{b:.4f}", _payload(args, spec, b, k)) for b in coms for k in pois]


def run_sweep(args: argparse.Namespace) -> int:
    from walker_sim.params import ParameterError, basin_com_distances

    from ..basin import poi as P
    from ..basin.study import STUDY, VERSION, evaluate_basin
    from ..runner import StudyRunError, StudyStoreError, run_study, write_results

    try:
        spec, params = _params_spec(args)
        pois = list(args.poi) if args.poi else list(P.POINTS_OF_INTEREST)
        for k in pois:
            P.point_of_interest(k)
        coms = (
            list(args.com)
            if args.com
            else (basin_com_distances(args.params) if not args.bag else []) or [params.com_distance]
        )
        tasks = sweep_tasks(spec, coms, pois, args)
        args.out.mkdir(parents=True, exist_ok=True)
        results = run_study(
            evaluate_basin,
            tasks,
            args.out / "basin_store.jsonl",
            scheduler=args.scheduler,
            workers=args.workers,
            progress=not args.no_progress,
            study=STUDY,
            version=VERSION,
        )
    except (StudyStoreError, P.POIError, ParameterError, FileNotFoundError, ValueError) as exc:
        print(f"walker-stability sweep: {exc}", file=sys.stderr)
        return 2
    except StudyRunError as exc:
        print(f"walker-stability sweep: {exc}", file=sys.stderr)
        return 1
    light = {k: {kk: vv for kk, vv in r.items() if kk not in ("edge",)} for k, r in results.items()}
    write_results(results, args.out / "basin_sweep.json", None, extra={"study": STUDY, "version": VERSION})
    write_results(
        light,
        args.out / "basin_sweep_summary.json",
        args.out / "basin_sweep.csv",
        extra={"study": STUDY, "version": VERSION},
    )
    write_sweep_figures(results, args.out)
    for key, r in results.items():
        print(_summary(key, r))
    return 0


# ---------------------------------------------------------------------------------------------------------
# figures


def _save(fig: Any, stem: Path) -> list[Path]:
    return save_figure(fig, stem.parent, stem.name, dpi=120)


def write_basin_figure(result: Mapping[str, Any], stem: Path, grid: Mapping[str, Any] | None = None) -> list[Path]:
    """One basin: the edge, the equilibrium point and (figure 5.8) the grid's stable/unstable points."""
    import numpy as np

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4.5))
    if grid is not None:
        g1, g2 = np.meshgrid(grid["axis1"], grid["axis2"])
        st = np.array(grid["stable"], dtype=bool)
        ax.plot(g1[st], g2[st], ".", color="tab:red", ms=2, label="grid: stable")
        ax.plot(g1[~st], g2[~st], ".", color="tab:blue", ms=2, label="grid: unstable")
    edge = np.array(result["edge"])
    ax.plot(*np.vstack([edge, edge[:1]]).T, "k-", lw=1, label=f"BoA edge ({result['evaluations']} evaluations)")
    ax.plot(*result["centre"], "k+", ms=10, label="equilibrium point")
    ax.set_xlabel("leg angle [rad]")
    ax.set_ylabel("leg angular velocity [rad/s]")
    ax.set_title(f"POI {result['poi']}, b/l = {100 * result['com_fraction']:.0f} %", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return _save(fig, stem)


def write_sweep_figures(results: Mapping[str, Mapping[str, Any]], out: Path) -> list[Path]:
    """Figures 5.9-5.16 (the BoA of each POI for every CoM) and 5.18/5.19 (areas, |offset| < pi/2)."""
    import numpy as np

    plt = pyplot()
    written: list[Path] = []
    ok = [r for r in results.values() if r.get("outcome") in ("ok", "edge_open")]
    for k in sorted({r["poi"] for r in ok}):
        fig, ax = plt.subplots(figsize=(6, 4.5))
        rows = sorted((r for r in ok if r["poi"] == k), key=lambda r: r["com_fraction"], reverse=True)
        for r in rows:
            edge = np.array(r["edge"])
            style = "-" if r["outcome"] == "ok" else ":"
            ax.plot(
                *np.vstack([edge, edge[:1]] if r["outcome"] == "ok" else [edge]).T,
                style,
                lw=1,
                label=f"CoM {100 * r['com_fraction']:.0f} %",
            )
            ax.plot(*r["centre"], "k+", ms=6)
        ax.set_xlabel(f"{'swing' if k <= 4 else 'stance'} leg angle [rad]")
        ax.set_ylabel("leg angular velocity [rad/s]")
        ax.set_title(f"BoA for point of interest {k} (figure 5.{8 + k})", fontsize=9)
        ax.legend(fontsize=7)
        ax.grid(True, alpha=0.3)
        fig.tight_layout()
        written += _save(fig, out / f"fig5_{8 + k}_boa_poi{k}")
    for stem, group, title in (
        ("fig5_18_boa_area_swing", (1, 2, 3, 4), "swing leg (POI 1-4)"),
        ("fig5_19_boa_area_stance", (5, 6, 7, 8), "stance leg (POI 5-8)"),
    ):
        fig, ax = plt.subplots(figsize=(6, 4))
        any_line = False
        for k in group:
            rows = sorted((r for r in ok if r["poi"] == k and r["outcome"] == "ok"), key=lambda r: r["com_fraction"])
            if rows:
                any_line = True
                ax.plot(
                    [100 * r["com_fraction"] for r in rows], [r["area_half_pi"] for r in rows], "o-", label=f"POI {k}"
                )
        if not any_line:
            plt.close(fig)
            continue
        ax.set_xlabel("CoM b/l [%]")
        ax.set_ylabel("BoA area, |angle offset| < pi/2 [rad^2/s]")
        ax.set_title(f"Area of the BoA, {title}", fontsize=9)
        ax.legend(fontsize=7)
        ax.grid(True, alpha=0.3)
        fig.tight_layout()
        written += _save(fig, out / stem)
    return written
