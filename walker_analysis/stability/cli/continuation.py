"""``walker-stability continuation``: follow the gait while one parameter moves (thesis 5.2).

From the seed's parameter value to --to in steps of --step (SI units: m, kg, rad for gamma),
each cycle started from the previous ones; stops where the gait loses stability (a multiplier leaves the
unit circle) or disappears, unless --past-instability. --both-ways also sweeps from the seed to --from.
Writes ``continuation.json``, ``continuation.csv`` and ``continuation.png/.pdf`` to --out.
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

# numpy, walker_sim.params and .runner are imported where they are used, like the studies: walker-stability
# --help then costs little more than the interpreter's start-up
from .common import add_seed_arguments, point_printer, seed_from_args, write_sweeps


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "continuation",
        help="follow the gait while one parameter moves (5.2)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_seed_arguments(p)
    p.add_argument("--parameter", required=True, help="b, r_g, gamma, M, m, mu_s, ... or a WalkerParams field")
    p.add_argument("--to", type=float, required=True, help="end value (SI)")
    p.add_argument("--from", dest="from_", type=float, help="with --both-ways: the other end (SI)")
    p.add_argument("--step", type=float, required=True, help="parameter step (SI)")
    p.add_argument("--past-instability", action="store_true", help="keep going after stability is lost")
    p.add_argument("--wall-time-limit", type=float, default=30.0, help="per point, s")
    from .impact_cycle import add_model_arguments

    add_model_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from walker_sim.params import ParameterError

    from ..continuation.follow import continue_cycle, parameter_field
    from ..seed import SeedError

    if args.model == "impact":  # the impact model's 3-D post-impact map
        from .impact_cycle import run_continuation

        return run_continuation(args)
    from ..cycle.limit_cycle import CycleSettings

    try:
        seed = seed_from_args(args)
        name = parameter_field(args.parameter)
        if not (args.step > 0 and math.isfinite(args.step)):
            raise ValueError(f"--step must be positive, got {args.step}")
    except (SeedError, ParameterError, ValueError) as exc:
        print(f"walker-stability continuation: {exc}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    settings = CycleSettings(rtol_monodromy=1e-10, wall_time_limit=args.wall_time_limit)

    say = point_printer(args.parameter, args.no_progress)
    ends = [args.to] + ([args.from_] if args.from_ is not None else [])
    results = [
        continue_cycle(
            seed.params,
            args.parameter,
            end,
            seed.state,
            seed.support,
            step=args.step,
            settings=settings,
            stop_when_lost=not args.past_instability,
            progress=say,
        )
        for end in ends
    ]
    write_sweeps(
        args.out, {"format": "walker_continuation/1", "seed": seed.describe(), "field": name}, results, args.parameter
    )
    return 0
