"""``walker-stability cycle``: the periodic gait by Newton shooting and its Floquet multipliers.

Seeded from a trial bag (its trial metadata: walker parameters and, for a simulated trial, the initial
state) or a parameter set + optional state. Writes to --out: ``cycle.json`` (fixed point, multipliers,
exponents, step metrics, Newton history; or the typed reason no gait was found), ``cycle_multipliers.csv``
and ``cycle_multipliers.png/.pdf`` (the multipliers against the unit circle, the exponents).
Exit status 0 when a gait was found, 1 when not, 2 on bad input.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path
from typing import Any

# numpy, walker_sim.params and .runner are imported where they are used, like the studies: walker-stability
# --help then costs little more than the interpreter's start-up
from .common import add_seed_arguments, pyplot, save_figure, seed_from_args, write_cycle_outcome

# --- the cycle subcommand -------------------------------------------------------------------------


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "cycle",
        help="limit cycle by Newton shooting + Floquet multipliers",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_seed_arguments(p)
    p.add_argument(
        "--exact-sign",
        action="store_true",
        help="use sign(v) of (2.22) instead of the smooth (4.12) (the Jacobian jumps at v = 0)",
    )
    p.add_argument("--rtol", type=float, default=1e-9, help="integrator tolerance of the shooting")
    p.add_argument("--settle-steps", type=int, default=3, help="steps walked from the seed before Newton")
    p.add_argument(
        "--section",
        default="heel_strike",
        help="Poincare section: heel_strike (default) or poi1..poi8 (table 4.1, as poi.py reads it)",
    )
    p.add_argument("--wall-time-limit", type=float, default=60.0, help="s")
    from .impact_cycle import add_model_arguments

    add_model_arguments(p)
    p.set_defaults(func=run)


def multiplier_rows(cycle: Any) -> list[dict[str, Any]]:
    import numpy as np

    rows = []
    for i in range(10):
        mu = cycle.floquet_multipliers[i]
        rows.append(
            {
                "index": i + 1,
                "floquet_re": mu.real,
                "floquet_im": mu.imag,
                "abs": abs(mu),
                "exponent_per_s": cycle.floquet_exponents[i],
                "exponent_product_qr_per_s": cycle.exponents_qr[i],
                "resolved_by": "product QR" if np.isnan(mu.real) else "dense eigen-solve",
                "poincare_re": cycle.poincare_multipliers[i].real,
                "poincare_im": cycle.poincare_multipliers[i].imag,
            }
        )
    return rows


def plot_cycle(cycle: Any, out: Path) -> list[Path]:
    import numpy as np

    from ..cycle.limit_cycle import nontrivial_multipliers

    plt = pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4.2))
    th = np.linspace(0, 2 * np.pi, 400)
    ax1.plot(np.cos(th), np.sin(th), "k-", lw=0.8)
    mu = nontrivial_multipliers(cycle.poincare_multipliers)
    ax1.plot(mu.real, mu.imag, "o", color="C3", label="heel-strike map (nontrivial)")
    ax1.set_aspect("equal")
    ax1.set_xlabel("Re μ")
    ax1.set_ylabel("Im μ")
    ax1.set_title(f"multipliers, T = {cycle.period:.5f} s")
    ax1.legend(loc="lower left", fontsize=8)
    lam = cycle.floquet_exponents
    ax2.bar(np.arange(1, 11), -lam, color=["C0" if not np.isnan(m.real) else "C1" for m in cycle.floquet_multipliers])
    ax2.set_yscale("symlog", linthresh=1e-2)
    ax2.set_xlabel("exponent index")
    ax2.set_ylabel("−λ [1/s] (blue: dense eig, orange: product QR)")
    ax2.set_title("Floquet exponents λ = ln|μ|/T")
    fig.tight_layout()
    return save_figure(fig, out, "cycle_multipliers")


def run(args: argparse.Namespace) -> int:
    from walker_sim.params import ParameterError

    from ..cycle.limit_cycle import CycleSettings, find_limit_cycle
    from ..seed import SeedError

    if args.model == "impact":  # the impact model's 3-D post-impact map
        from .impact_cycle import run_cycle

        return run_cycle(args)
    try:
        seed = seed_from_args(args)
        from ..cycle.limit_cycle import section_code

        section_code(args.section)
        settings = CycleSettings(
            smooth=not args.exact_sign,
            rtol=args.rtol,
            settle_steps=args.settle_steps,
            wall_time_limit=args.wall_time_limit,
            section=args.section,
        )
    except (SeedError, ParameterError, ValueError) as exc:
        print(f"walker-stability cycle: {exc}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    print(f"cycle: {seed.describe()}", file=sys.stderr)
    outcome = find_limit_cycle(
        seed.params,
        seed.state,
        seed.support,
        settings,
        progress=lambda msg: args.no_progress or print(f"  {msg}", file=sys.stderr),
    )
    data: dict[str, Any] = {
        "format": "walker_cycle/1",
        "seed": seed.describe(),
        "seed_notes": list(seed.notes),
        "status": outcome.status,
        "message": outcome.message,
    }
    c = write_cycle_outcome(args.out, data, outcome)
    if c is None:
        return 1
    rows = multiplier_rows(c)
    with open(args.out / "cycle_multipliers.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    plot_cycle(c, args.out)
    print(
        f"{outcome.message}; stable: {c.stable}; exponents [1/s]: "
        + ", ".join(f"{v:.5g}" for v in c.floquet_exponents)
        + f"; {c.wall_time:.2f} s"
    )
    return 0
