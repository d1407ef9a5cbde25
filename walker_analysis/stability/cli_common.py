"""What the ``walker-stability`` subcommands share: the seed options, JSON output and figure files."""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from .seed import StudySeed
# .seed (the physics core: numba, scipy) is imported where it is used: building the parsers stays cheap


def add_seed_arguments(p: argparse.ArgumentParser) -> None:
    """``--bag`` or ``--params`` (one of them), ``--state``, ``--out``."""
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--bag", help="a trial bag: its trial metadata seeds the study")
    src.add_argument("--params", help="parameter set: bundled name (e.g. table5_1) or a YAML file")
    p.add_argument("--state", help="initial state, 10 comma-separated SI values (x,y,th1,th2,xd,yd,w1,w2,z1,z2); "
                                   "default: the trial's or parameter set's initial condition")
    p.add_argument("--out", required=True, type=Path, help="output directory")


def seed_from_args(args: argparse.Namespace) -> StudySeed:
    """The study's seed (proposed Hunt-Crossley model: the one with variational equations and contact forces)."""
    from .seed import SeedError, seed_from_bag, seed_from_params
    if args.bag:
        if args.state:
            raise SeedError("--state goes with --params (a bag brings its own state)")
        return seed_from_bag(args.bag, model="hunt_crossley")
    state = None
    if args.state:
        try:
            state = [float(v) for v in args.state.split(",")]
        except ValueError as exc:
            raise SeedError(f"--state: {exc}") from exc
    return seed_from_params(args.params, "hunt_crossley", state)


def write_json(path: Path, data: Any) -> None:
    path.write_text(json.dumps(data, indent=1, default=_json_default) + "\n")


def _json_default(obj: Any) -> Any:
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
