"""What the ``walker-stability`` subcommands share: the seed options, JSON output, figure files and the
continuation sweeps' output (both models)."""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

# numpy, walker_sim.params and .runner are imported where they are used, like the studies: walker-stability
# --help then costs little more than the interpreter's start-up

if TYPE_CHECKING:
    from ..seed import StudySeed
# .seed (the physics core: numba, scipy) is imported where it is used: building the parsers stays cheap


def add_seed_arguments(p: argparse.ArgumentParser) -> None:
    """``--bag`` or ``--params`` (one of them), ``--initial-state``, ``-o/--out``."""
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--bag", help="a trial bag: its trial metadata seeds the study")
    src.add_argument("--params", help="parameter set: bundled name (e.g. table5_1) or a YAML file")
    p.add_argument(
        "--initial-state",
        dest="state",
        help="initial state, 10 comma-separated SI values (x,y,th1,th2,xd,yd,w1,w2,z1,z2); "
        "default: the trial's or parameter set's initial condition",
    )
    p.add_argument("--state", dest="state", help=argparse.SUPPRESS)  # renamed: --initial-state
    p.add_argument("-o", "--out", required=True, type=Path, help="output directory")


def seed_from_args(args: argparse.Namespace) -> StudySeed:
    """The study's seed (proposed Hunt-Crossley model: the one with variational equations and contact forces)."""
    from ..seed import SeedError, seed_from_bag, seed_from_params

    if args.bag:
        if args.state:
            raise SeedError("--initial-state goes with --params (a bag brings its own state)")
        return seed_from_bag(args.bag, model="hunt_crossley")
    state = None
    if args.state:
        try:
            state = [float(v) for v in args.state.split(",")]
        except ValueError as exc:
            raise SeedError(f"--initial-state: {exc}") from exc
    return seed_from_params(args.params, "hunt_crossley", state)


def write_json(path: Path, data: Any) -> None:
    path.write_text(json.dumps(data, indent=1, default=_json_default) + "\n")


def write_cycle_outcome(out: Path, data: dict[str, Any], outcome: Any) -> Any:
    """Write ``cycle.json`` for a cycle search (``data`` plus the cycle's fields when one was found).

    Returns the cycle, or None after printing why none was found (the command then exits 1)."""
    if outcome.cycle is None:
        write_json(out / "cycle.json", data)
        print(f"walker-stability cycle: {outcome.message}", file=sys.stderr)
        return None
    data.update(outcome.cycle.to_dict())
    write_json(out / "cycle.json", data)
    return outcome.cycle


def _json_default(obj: Any) -> Any:
    import numpy as np

    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, complex):
        return [obj.real, obj.imag]
    raise TypeError(f"not JSON serialisable: {type(obj)}")


def pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend (the studies draw files, never windows)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: Any, out: Path, stem: str, dpi: int = 150) -> list[Path]:
    """``out/stem.png`` and ``out/stem.pdf``; closes the figure; returns the two paths."""
    paths = [out / f"{stem}.png", out / f"{stem}.pdf"]
    for path in paths:
        fig.savefig(path, dpi=dpi if path.suffix == ".png" else None, bbox_inches="tight")
    pyplot().close(fig)
    return paths


# continuation sweeps: written by `continuation` for both models (cli/impact_cycle.py for the impact model)


def point_printer(parameter: str, quiet: bool = False) -> Any:
    """A progress callback printing each continuation point on stderr (nothing when ``quiet``)."""

    def say(pt: Any) -> None:
        if quiet:
            return
        print(
            f"  {parameter} = {pt.value:.6g}: {pt.status}"
            + (f", T = {pt.period:.5f} s, max|mu| = {pt.max_multiplier:.4f}" if pt.found else f" ({pt.message})"),
            file=sys.stderr,
        )

    return say


def write_sweeps(out: Any, header: dict[str, Any], results: list[Any], parameter: str) -> None:
    """continuation.json (``header`` + the sweeps), continuation.csv and the figure; the summaries on stdout."""
    write_json(out / "continuation.json", dict(header, sweeps=[r.to_dict() for r in results]))
    with open(out / "continuation.csv", "w", newline="") as fh:
        rows = [dict(p.to_row(), sweep=i) for i, r in enumerate(results) for p in r.points]
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    plot_continuation(results, out, parameter)
    for r in results:
        print(r.summary)


def plot_continuation(results: list[Any], out: Any, parameter: str) -> None:
    """continuation.png/.pdf: period, step length, hip velocity and max |mu| along the sweeps."""
    import numpy as np

    plt = pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5), sharex=True)
    for res in results:
        pts = [p for p in res.points if p.found]
        v = np.array([p.value for p in pts])
        for ax, key, label in (
            (axes[0, 0], "period", "step period [s]"),
            (axes[0, 1], "step_length", "step length [m]"),
            (axes[1, 0], "hip_velocity", "hip velocity [m/s]"),
            (axes[1, 1], "max_multiplier", "max |μ| (nontrivial)"),
        ):
            ax.plot(v, [getattr(p, key) for p in pts], "o-", ms=3, color="C0")
            ax.set_ylabel(label)
        for p in res.points:
            if not p.found:
                for ax in axes.flat:
                    ax.axvline(p.value, color="C3", ls=":", lw=1)
    axes[1, 1].axhline(1.0, color="k", lw=0.8)
    for ax in axes[1]:
        ax.set_xlabel(parameter)
    fig.suptitle(" | ".join(r.summary.split("; ")[1] if "; " in r.summary else r.summary for r in results), fontsize=8)
    fig.tight_layout()
    save_figure(fig, out, "continuation")


def resume_command(study: str, argv: list[str] | None = None) -> str:
    """The command line that continues an interrupted study: this one with ``--resume``."""
    import shlex

    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] == study:
        args = args[1:]
    if "--resume" not in args:
        args.append("--resume")
    return shlex.join(["walker-stability", study, *args])
