"""``walker-stability cycle|continuation --model impact``: the impact model's gait on its 3-D post-impact
Poincare map (:mod:`.impact_cycle`).

``--state`` takes the impact model's 4 values [theta_st, theta_sw, theta_st_dot, theta_sw_dot] (rad, rad/s;
default the parameter set's (5.2)) or 3 values of the post-impact section [theta_st, theta_st_dot,
theta_sw_dot]. A 4-value state is first walked ``--settle-steps`` heel strikes (at least one) onto the
section; a state that never gets there is bad input (exit 2). Exit 1 when Newton finds no gait.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np
# numpy, walker_sim.params and .runner are imported where they are used, like the studies: walker-stability
# --help then costs little more than the interpreter's start-up

from walker_sim.names import IMPACT_VARIANTS, MODELS

from .common import point_printer, pyplot, save_figure, write_cycle_outcome, write_sweeps

if TYPE_CHECKING:
    from ..seed import StudySeed
# .impact_cycle, .seed and walker_sim.impact_model are imported where they are used: registering the options
# must not load the studies (numba)


def add_model_arguments(p: argparse.ArgumentParser) -> None:
    """``--model`` and ``--impact-variant`` (for the cycle and continuation subcommands)."""
    p.add_argument(
        "--model",
        default="hunt_crossley",
        choices=MODELS,
        help="proposed model (default) or the impact model of 2.4 (3-D post-impact Poincare map; "
        "--initial-state then takes its 4 values, or 3 on the post-impact section)",
    )
    p.add_argument(
        "--impact-variant",
        default="thesis",
        choices=IMPACT_VARIANTS,
        help="impact map of the impact model (default thesis: point-mass legs in the impact)",
    )


def _seed(args: argparse.Namespace, settings: Any) -> tuple[StudySeed, np.ndarray]:
    """The seed and its post-impact section state z; SeedError naming the field on bad input."""
    import numpy as np

    from walker_sim import impact_model as im

    from ..cycle.impact_cycle import SECTION_NAMES, to_section
    from ..seed import SeedError, seed_from_bag, seed_from_params

    if args.bag:
        if args.state:
            raise SeedError("--initial-state goes with --params (a bag brings its own state)")
        seed = seed_from_bag(args.bag, model="impact")
        field = "the trial's impact-model initial state"
    else:
        values = None
        if args.state:
            try:
                values = [float(v) for v in args.state.split(",")]
            except ValueError as exc:
                raise SeedError(f"--initial-state: {exc}") from exc
            if len(values) not in (3, 4):
                raise SeedError(
                    f"--initial-state: the impact model takes 4 values (theta_st, theta_sw, theta_st_dot, "
                    f"theta_sw_dot) or 3 of its post-impact section ({', '.join(SECTION_NAMES)}), "
                    f"got {len(values)}"
                )
        if values is not None and len(values) == 3:
            if not all(math.isfinite(v) for v in values):
                raise SeedError("--initial-state: must contain only finite numbers")
            seed = seed_from_params(args.params, "impact", None)
            return seed, np.array(values)
        seed = seed_from_params(args.params, "impact", values)
        field = "--initial-state" if values is not None else f"{args.params}: initial_state_impact"
    try:
        z = to_section(seed.params, seed.state, settings, max(1, args.settle_steps))
    except im.NoHeelStrike as exc:
        raise SeedError(f"{field}: never reaches a heel strike: {exc}") from None
    return seed, z


def plot_multipliers(mu: np.ndarray, period: float, out: Path) -> list[Path]:
    import numpy as np

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(4.6, 4.4))
    th = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.cos(th), np.sin(th), "k-", lw=0.8)
    ax.plot(mu.real, mu.imag, "o", color="C3", label="post-impact map")
    ax.set_aspect("equal")
    ax.set_xlabel("Re μ")
    ax.set_ylabel("Im μ")
    ax.set_title(f"impact model multipliers, T = {period:.5f} s")
    ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    return save_figure(fig, out, "cycle_multipliers")


def run_cycle(args: argparse.Namespace) -> int:
    from walker_sim.params import ParameterError

    from ..cycle.impact_cycle import ImpactCycleSettings, find_impact_cycle
    from ..seed import SeedError

    settings = ImpactCycleSettings(variant=args.impact_variant, wall_time_limit=args.wall_time_limit)
    try:
        if args.section != "heel_strike":
            raise ValueError("--section: the impact model has only its post-impact section (heel_strike)")
        seed, z = _seed(args, settings)
    except (SeedError, ParameterError, ValueError) as exc:
        print(f"walker-stability cycle: {exc}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    print(f"cycle: {seed.describe()}, {args.impact_variant} impact map", file=sys.stderr)
    outcome = find_impact_cycle(
        seed.params,
        z,
        settings,
        on_section=True,
        progress=lambda msg: args.no_progress or print(f"  {msg}", file=sys.stderr),
    )
    data: dict[str, Any] = {
        "format": "walker_impact_cycle/1",
        "seed": seed.describe(),
        "seed_notes": list(seed.notes),
        "status": outcome.status,
        "message": outcome.message,
    }
    c = write_cycle_outcome(args.out, data, outcome)
    if c is None:
        return 1
    with open(args.out / "cycle_multipliers.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["index", "poincare_re", "poincare_im", "abs", "exponent_per_s"])
        for i, (mu, lam) in enumerate(zip(c.multipliers, c.exponents)):
            w.writerow([i + 1, mu.real, mu.imag, abs(mu), lam])
    plot_multipliers(c.multipliers, c.period, args.out)
    print(
        f"{outcome.message}; fixed point [{', '.join(f'{v:.5f}' for v in c.fixed_point)}]; "
        f"|mu| {', '.join(f'{abs(v):.4f}' for v in c.multipliers)}; stable: {c.stable}; "
        f"T {c.period:.4f} s, L {c.step_length:.4f} m, v {c.hip_velocity:.4f} m/s"
    )
    return 0


def run_continuation(args: argparse.Namespace) -> int:
    from walker_sim.params import ParameterError

    from ..continuation.follow import parameter_field
    from ..continuation.impact import continue_impact_cycle
    from ..cycle.impact_cycle import ImpactCycleSettings
    from ..seed import SeedError

    settings = ImpactCycleSettings(variant=args.impact_variant, wall_time_limit=args.wall_time_limit)
    args.settle_steps = 1
    try:
        name = parameter_field(args.parameter)
        if not (args.step > 0 and math.isfinite(args.step)):
            raise ValueError(f"--step must be positive, got {args.step}")
        seed, z = _seed(args, settings)
    except (SeedError, ParameterError, ValueError) as exc:
        print(f"walker-stability continuation: {exc}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    ends = [args.to] + ([args.from_] if args.from_ is not None else [])
    results = [
        continue_impact_cycle(
            seed.params,
            args.parameter,
            end,
            z,
            step=args.step,
            settings=settings,
            on_section=True,
            stop_when_lost=not args.past_instability,
            progress=point_printer(args.parameter, args.no_progress),
        )
        for end in ends
    ]
    write_sweeps(
        args.out,
        {
            "format": "walker_continuation/1",
            "model": "impact",
            "impact_variant": args.impact_variant,
            "seed": seed.describe(),
            "field": name,
        },
        results,
        args.parameter,
    )
    return 0
