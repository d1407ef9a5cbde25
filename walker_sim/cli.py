"""``walker``: the project's command line without ROS.

walker simulate --params table5_1 --model hunt_crossley --duration 30 --json
walker params            # list the bundled parameter sets
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING

from .longrun import Interrupt, Progress, bounded_float, run_cli
from .names import IMPACT_VARIANTS, MODELS

if TYPE_CHECKING:
    import numpy as np

# .params (numpy, yaml) and .simulation (numba, scipy) are imported where they are used: --help stays cheap

MAX_DURATION = 1e7  # s of simulated time: the simulation node's bound on its duration parameter


def _parse_state(text: str) -> list[float]:
    from .params import ParameterError

    try:
        return [float(v) for v in text.replace(" ", "").split(",") if v != ""]
    except ValueError:
        raise ParameterError("initial-state", f"must be comma-separated numbers, got {text!r}") from None


def _json_number(value: float) -> float | None:
    return value if math.isfinite(value) else None


def _cmd_simulate(args: argparse.Namespace, interrupt: Interrupt) -> int:
    from .params import load_params
    from .simulation import simulate  # the physics core (numba) only when a command runs

    params = load_params(args.params)
    support = None
    state: Sequence[float] | np.ndarray
    if args.initial_state:
        state = _parse_state(args.initial_state)
    else:  # the parameter set's own gait, as the simulator node starts
        from walker_sim.gait_start import trial_start

        start = trial_start(params, args.model)
        state, support = start.state, start.support
        if not args.quiet and not args.json:
            print(f"initial state: {start.source}", file=sys.stderr)
    with Progress("walker simulate", args.duration, enabled=not args.quiet, force=True, delay=3.0) as bar:
        result = simulate(
            params,
            args.model,
            args.duration,
            state,
            impact_variant=args.impact_variant,
            integrator=args.integrator,
            progress=bar.update,
            stop=interrupt,
            initial_support=support,
        )
    if args.json:
        out = result.to_dict()
        out["steps"] = [
            {k: (_json_number(v) if isinstance(v, float) else v) for k, v in s.items()} for s in out["steps"]
        ]
        json.dump(out, sys.stdout)
        sys.stdout.write("\n")
        return 0
    print(
        f"model {result.model}"
        + (f" ({result.impact_variant} impact map)" if result.impact_variant else "")
        + f", parameters {params.name}, {result.duration:.3f} s simulated in {result.wall_time:.2f} s"
    )
    print(
        f"{'step':>5} {'strike [s]':>11} {'leg':>3} {'period [s]':>11} {'length [m]':>11} "
        f"{'v_hip [m/s]':>11} {'lead [rad]':>11} {'trail [rad]':>11}"
    )
    for s in result.steps:
        print(
            f"{s.index:5d} {s.heel_strike_time:11.4f} {s.stance_leg:3d} {s.step_period:11.5f} {s.step_length:11.5f} "
            f"{s.hip_velocity:11.5f} {s.lead_angle:11.5f} {s.trail_angle:11.5f}"
        )
    print(f"{len(result.steps)} steps; " + (f"ended: {result.fell}" if result.fell else "walking at the end"))
    return 0


def _cmd_params(args: argparse.Namespace, interrupt: Interrupt) -> int:
    from .params import bundled_names, load_params

    for name in bundled_names():
        p = load_params(name)
        print(
            f"{name:12s} {p.label:10s} l={p.leg_length:.4f} m  b={p.com_distance:.4f} m  r_g={p.radius_of_gyration:.4f} m  "
            f"m={p.leg_mass:.4f} kg  M={p.hip_mass:.4f} kg  gamma={math.degrees(p.ramp_angle):.2f} deg"
        )
    return 0


def _cmd_trials(args: argparse.Namespace, interrupt: Interrupt) -> int:
    from .continuation import trial_gaits

    models = (
        [("hunt_crossley", "thesis")] + [("impact", v) for v in IMPACT_VARIANTS]
        if args.model == "all"
        else [(args.model, args.impact_variant)]
    )
    table = {}
    with Progress("walker trials", 6 * len(models), force=True, delay=3.0) as bar:
        for model, variant in models:
            if interrupt.requested:
                break
            key = model if model == "hunt_crossley" else f"impact/{variant}"
            table[key] = trial_gaits(model, variant, stop=interrupt, done=lambda label: bar.advance())
    if args.json:
        json.dump(table, sys.stdout, default=_json_number)
        sys.stdout.write("\n")
        return 0
    for key, rows in table.items():
        print(f"{key}: gait of each trial (mean over the last 10 steps, after continuation from L#4)")
        print(
            f"  {'trial':5s} {'b/l':>6s} {'period [s]':>11s} {'length [m]':>11s} {'v_hip [m/s]':>11s} {'last change':>11s}  status"
        )
        for label, r in rows.items():
            status = r["fell"] or "walking"
            print(
                f"  {label:5s} {r['b_over_l']:6.3f} {r['step_period']:11.4f} {r['step_length']:11.4f} "
                f"{r['hip_velocity']:11.4f} {r['last_relative_change']:11.1e}  {status}"
            )
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="walker", description="Passive dynamic walker testbed tools (no ROS needed).")
    sub = parser.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("simulate", help="simulate a walking trial and print its steps")
    sim.add_argument(
        "--params", default="table5_1", help="bundled parameter set name or a YAML path (default table5_1)"
    )
    sim.add_argument("--model", default="hunt_crossley", choices=MODELS)
    sim.add_argument(
        "--duration",
        type=bounded_float(0.0, MAX_DURATION, "s"),
        default=30.0,
        help=f"simulated time, s (default 30; at most {MAX_DURATION:g}, as the simulation node); "
        "progress on stderr after 3 s, Ctrl-C prints the steps so far and exits 130",
    )
    sim.add_argument(
        "--initial-state",
        default=None,
        help="comma-separated state: 10 values for hunt_crossley (2.26), 4 for impact; default the thesis's (5.1)/(5.2)",
    )
    sim.add_argument(
        "--impact-variant",
        default="thesis",
        choices=IMPACT_VARIANTS,
        help="impact map of the impact model: thesis (2.57)-(2.63) with point-mass legs (default), "
        "derived (with the legs' inertia) or printed (as first read); docs/physics.md",
    )
    sim.add_argument(
        "--integrator",
        default="fast",
        choices=("fast", "reference"),
        help="fast compiled Rodas4 or the scipy BDF reference (hunt_crossley only)",
    )
    sim.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    sim.add_argument("--quiet", "-q", action="store_true", help="no progress on stderr")
    sim.set_defaults(func=_cmd_simulate)
    tri = sub.add_parser("trials", help="gait of the validation trials L#1-L#6 (thesis 5.4) for both models")
    tri.add_argument("--model", default="all", choices=("all", *MODELS))
    tri.add_argument("--impact-variant", default="thesis", choices=IMPACT_VARIANTS)
    tri.add_argument("--json", action="store_true")
    tri.set_defaults(func=_cmd_trials)
    par = sub.add_parser("params", help="list the bundled parameter sets")
    par.set_defaults(func=_cmd_params)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from .errors import WalkerError

    try:
        return run_cli(f"walker {args.command}", lambda interrupt: args.func(args, interrupt))
    except WalkerError as exc:  # any package's refusal: one line, exit 2
        print(f"walker: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
