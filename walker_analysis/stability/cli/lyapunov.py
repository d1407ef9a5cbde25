"""``walker-stability lyapunov``: Lyapunov spectrum by Benettin's method (thesis 4.2, 5.5.1).

Walks --settle-steps from the seed onto the gait, then integrates the smooth model with its variational
equations for --duration simulated seconds (default 8450, the thesis's run), re-orthonormalising by
Gram-Schmidt. Checkpoints to --out/lyapunov_checkpoint.npz (--resume continues it). Writes
``lyapunov.json`` (final and tail-averaged exponents, comparison with table 5.4 and, with --floquet, with
the Floquet exponents of the limit cycle), ``lyapunov_running.csv`` and the figures ``fig5_6_lyapunov``
(running exponents, two close views) and ``fig5_7_lyapunov_relative_error`` (.png/.pdf).
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np
# numpy, walker_sim.params and .runner are imported where they are used, like the studies: walker-stability
# --help then costs little more than the interpreter's start-up

from walker_sim.longrun import INTERRUPTED, Interrupt

from .common import add_seed_arguments, pyplot, resume_command, save_figure, seed_from_args, write_json


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "lyapunov",
        help="Lyapunov spectrum by Benettin's method (4.2)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_seed_arguments(p)
    p.add_argument("--duration", type=float, default=8450.0, help="simulated s (default 8450, table 5.4)")
    p.add_argument(
        "--reorth-interval",
        type=float,
        default=0.0,
        help="fixed Gram-Schmidt interval [s] like the thesis's t_step (default 0: adaptive)",
    )
    p.add_argument(
        "--all-by-gram-schmidt",
        action="store_true",
        help="resolve all ten exponents by Gram-Schmidt pieces (slower); default: the tenth by "
        "Liouville's formula, mean tr J minus the other nine",
    )
    p.add_argument("--rtol", type=float, default=1e-8)
    p.add_argument("--record-interval", type=float, default=1.0, help="s between saved running exponents")
    p.add_argument("--settle-steps", type=int, default=20)
    p.add_argument("--resume", action="store_true", help="continue the checkpoint in --out")
    p.add_argument("--floquet", action="store_true", help="also find the limit cycle and compare")
    p.add_argument("--wall-time-limit", type=float, default=float("inf"), help="s")
    p.set_defaults(func=run)


def plot(run: Any, out: Any, reference: np.ndarray) -> None:
    import numpy as np

    plt = pyplot()
    t, lam = run.times, run.running
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for i in range(lam.shape[1]):
        a1.plot(t, lam[:, i], lw=0.9, label=f"λ{i + 1}")
    a1.set_yscale("symlog", linthresh=1.0)
    a1.set_xlabel("time [s]")
    a1.set_ylabel("λ [1/s]")
    a1.set_title("running Lyapunov exponents")
    a1.legend(fontsize=6, ncol=2)
    for i in range(5):
        a2.plot(t, lam[:, i], lw=0.9, label=f"λ{i + 1}")
    a2.set_ylim(-2.5 * max(1.0, abs(reference[4])), 0.5)
    a2.set_xlabel("time [s]")
    a2.set_title("close view: λ1..λ5")
    a2.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, out, "fig5_6_lyapunov")
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for i in range(lam.shape[1]):
        if abs(reference[i]) > 1e-2:
            ax.semilogy(t, np.abs(lam[:, i] / reference[i] - 1.0) + 1e-16, lw=0.9, label=f"λ{i + 1}")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("|λ(t)/λ_ref − 1|")
    ax.set_title("relative error against the reference (Floquet if computed, else final values)", fontsize=9)
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    save_figure(fig, out, "fig5_7_lyapunov_relative_error")


def run(args: argparse.Namespace) -> int:
    from walker_sim.params import ParameterError

    from ..cycle.limit_cycle import CycleError, CycleSettings, find_limit_cycle, to_section
    from ..lyapunov.benettin import THESIS_TABLE_5_4, LyapunovSettings, lyapunov_spectrum
    from ..seed import SeedError

    try:
        seed = seed_from_args(args)
        settings = LyapunovSettings(
            rtol=args.rtol,
            reorth_interval=args.reorth_interval,
            liouville_last=not args.all_by_gram_schmidt,
            record_interval=args.record_interval,
            wall_time_limit=args.wall_time_limit,
        )
        if not args.duration > 0:
            raise ValueError(f"--duration must be positive, got {args.duration}")
    except (SeedError, ParameterError, ValueError) as exc:
        print(f"walker-stability lyapunov: {exc}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    checkpoint = args.out / "lyapunov_checkpoint.npz"
    try:
        start = to_section(seed.params, seed.state, seed.support, CycleSettings(), steps=max(1, args.settle_steps))
    except CycleError as exc:
        print(f"walker-stability lyapunov: {exc}", file=sys.stderr)
        write_json(args.out / "lyapunov.json", {"status": exc.status, "message": str(exc)})
        return 1
    last = [time.perf_counter()]

    def progress(t: float, lam: np.ndarray) -> None:
        if not args.no_progress and time.perf_counter() - last[0] > 10.0:
            last[0] = time.perf_counter()
            print(f"  t = {t:.0f} s: " + ", ".join(f"{v:.4g}" for v in lam), file=sys.stderr)

    print(
        f"integrating {args.duration:g} s from t = 0{' (or the checkpoint)' if args.resume else ''}; Ctrl-C "
        f"writes {checkpoint} and stops",
        file=sys.stderr,
        flush=True,
    )
    try:
        with Interrupt() as interrupt:
            res = lyapunov_spectrum(
                seed.params,
                start,
                args.duration,
                (0, True),
                settings,
                checkpoint=checkpoint,
                resume=args.resume,
                progress=progress,
                stop=interrupt,
            )
    except ValueError as exc:
        print(f"walker-stability lyapunov: {exc}", file=sys.stderr)
        return 2
    if res.status == "interrupted":
        print(
            f"walker-stability lyapunov: {res.message}; checkpoint {checkpoint}; continue with:\n  "
            f"{resume_command('lyapunov')}",
            file=sys.stderr,
        )
        return INTERRUPTED
    data: dict[str, Any] = {
        "format": "walker_lyapunov_result/1",
        "seed": seed.describe(),
        **res.to_dict(),
        "thesis_table_5_4": THESIS_TABLE_5_4.tolist(),
    }
    reference = res.exponents
    if args.floquet:
        outcome = find_limit_cycle(seed.params, seed.state, seed.support)
        if outcome.cycle is not None:
            fl = outcome.cycle.floquet_exponents
            reference = fl
            data["floquet_exponents_per_s"] = fl.tolist()
            data["relative_difference_to_floquet"] = [
                (float(l / f - 1.0) if abs(f) > 0.01 else None) for l, f in zip(res.tail_mean, fl)
            ]
            data["neutral_abs_per_s"] = [float(abs(l)) for l, f in zip(res.tail_mean, fl) if abs(f) <= 0.01]
        else:
            data["floquet"] = outcome.message
    write_json(args.out / "lyapunov.json", data)
    with open(args.out / "lyapunov_running.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t_s"] + [f"lambda{i + 1}_per_s" for i in range(10)])
        for t, row in zip(res.times, res.running):
            w.writerow([f"{t:.6g}"] + [f"{v:.10g}" for v in row])
    if res.running.shape[0]:
        plot(res, args.out, reference)
    print(
        f"{res.message} ({res.status}); wall {res.wall_time_total:.1f} s; exponents [1/s]: "
        + ", ".join(f"{v:.5g}" for v in res.tail_mean)
    )
    return 0 if res.status in ("done", "wall_time") else 1
