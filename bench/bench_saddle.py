"""Benchmark: the period-2 saddle's early verdict.

By default POI 2 at b = 0.065 m (b/l = 16 %, Table 5.5's walker otherwise), where the gait's slowest multiplier
is a flip (-0.834) and the basin's edge is the stable manifold of a period-2 saddle; ``--poi 3 --com 0.2032``
(b/l = 50 %) is the limping saddle, ~1.1 from the cycle, found from a trajectory that waits at it:

(a) the saddle (its multiplier, distance from the cycle, measured margin) and the time to find it;
(b) the basin traced with the default oracle (contraction region + saddle, 200 steps) at ``--resolution``:
    evaluations, wall time, per-evaluation median / mean;
(c) the same-run baseline: ``--points`` of the tracer's points judged again full length (no early decision, the
    same 200-step criterion): per-evaluation median / mean, the agreement of the verdicts and each
    disagreement's distance from the traced edge in resolution cells;
(d) ``--grid`` points uniform over the basin's bounding box, default oracle against full length.

    python bench/bench_saddle.py [--poi 2 --com 0.065] [--resolution 1e-3] [--points 2000] [--grid 1000] [--quick]

``--quick``: resolution 1e-2, 300 / 300 points. Ends with one line: saddle_median_ms=<a> full_median_ms=<b>
saddle_mean_ms, full_mean_ms, basin_wall_s, evaluations, agreement, max_disagreement_cells, grid_agreement.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from bench_evaluation import check_uniform, disagreement_cells, judge_tracer_sample, report, trace  # noqa: E402
from machine_info import describe  # noqa: E402

from walker_analysis.stability.basin import poi as P  # noqa: E402
from walker_sim.params import load_params  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--resolution", type=float, default=1e-3)
    ap.add_argument("--points", type=int, default=2000)
    ap.add_argument("--grid", type=int, default=1000)
    ap.add_argument("--poi", type=int, default=2)
    ap.add_argument("--com", type=float, default=0.065, help="CoM distance b [m] (default 0.065: b/l = 16 %%)")
    ap.add_argument("--arm-radius", type=float, default=0.15)
    ap.add_argument("--quick", action="store_true", help="resolution 1e-2, 300 / 300 points")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if args.quick:
        args.resolution, args.points, args.grid = 1e-2, min(args.points, 300), min(args.grid, 300)
    print(f"{describe()}; load average {os.getloadavg()[0]:.1f}", flush=True)
    base = load_params("table5_5")
    target = base.replace(com_distance=args.com)
    cycle = P.cycle_at_poi(target, P.point_of_interest(args.poi), *P.gait_state(target, start=base))
    limits = P.EvaluationLimits()
    full = dataclasses.replace(limits, early_decision=False)
    t0 = time.perf_counter()
    oracle = P.SectionOracle(cycle, limits)  # the contraction region and the saddle
    setup = time.perf_counter() - t0
    saddle = cycle.saddle
    print(
        f"oracle: {limits}\n(a) contraction region {cycle.contraction.to_dict() if cycle.contraction else None}; "
        f"saddle {saddle.to_dict() if saddle else None} ({setup:.2f} s for both)",
        flush=True,
    )
    if saddle is None:
        print("no period-2 saddle at this walker and POI: nothing to measure", file=sys.stderr)
        return 1
    edge, wall, ms = trace(oracle, args.resolution, args.arm_radius)
    print(
        f"(b) basin, default oracle: {edge.evaluations} evaluations, "
        f"{'closed' if edge.closed else 'OPEN: ' + edge.message}, {wall:.1f} s, per evaluation median "
        f"{np.median(ms):.2f} ms, mean {np.mean(ms):.2f} ms; area {edge.area() if edge.closed else float('nan'):.4f}"
        f" rad^2/s; outcomes {dict(oracle.outcomes)}",
        flush=True,
    )
    c = oracle.centre
    cell = args.resolution * args.arm_radius
    rng = np.random.default_rng(args.seed)
    picked, verdict, ref, ref_ms = judge_tracer_sample(cycle, oracle, edge, rng, args.points, full)
    print(
        f"(c) same-run baseline, full length on {len(picked)} of those points: per evaluation median "
        f"{np.median(ref_ms):.2f} ms, mean {np.mean(ref_ms):.2f} ms (default oracle: median {np.median(ms):.2f} ms, "
        f"mean {np.mean(ms):.2f} ms)",
        flush=True,
    )
    cells = disagreement_cells(edge, picked, verdict, ref, cell)
    agreement = report("(c) default oracle vs full length, the tracer's points", verdict, ref, cells)
    grid, _ = check_uniform(cycle, c, edge, rng, args.grid, limits, full, cell, "full length")
    print(f"load average {os.getloadavg()[0]:.1f}")
    print(
        f"saddle_median_ms={np.median(ms):.3f} full_median_ms={np.median(ref_ms):.3f} "
        f"saddle_mean_ms={np.mean(ms):.3f} full_mean_ms={np.mean(ref_ms):.3f} basin_wall_s={wall:.2f} evaluations={edge.evaluations} "
        f"agreement={agreement:.5f} max_disagreement_cells={cells.max() if len(cells) else 0.0:.3f} "
        f"grid_agreement={grid:.5f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
