"""Benchmark: the cost of one stability evaluation and the early decision (issue 14, goals 2 and 3).

On the figure 5.8 case (POI 1, b/l = 0.35, Table 5.5, resolution 1e-4, arm 0.15):

(a) the basin traced with the early decision (the default oracle): wall time, evaluations (next to the
    thesis's 8043), median / mean wall time per evaluation;
(b) the same-run baseline: ``--points`` (default 2000) of the points (a) evaluated, drawn at random, judged
    again at full length (``EvaluationLimits(early_decision=False)``, the verdict of docs/results/figure_5_8.md):
    their median wall time per evaluation, and the agreement of the verdicts: the fraction that agree and,
    for each disagreement, its distance from the traced edge in units of the resolution cell (resolution x arm
    in the scaled plane) -- the issue's check: >= 99.9 % and every disagreement within one cell.

    nice -n 10 python bench/bench_evaluation.py [--points 2000] [--resolution 1e-4] [--quick]

``--quick``: resolution 1e-2 and 300 points (about a minute). Ends with one line:
evaluation_median_ms=<a> full_median_ms=<b> evaluation_mean_ms, full_mean_ms, basin_wall_s=<c> evaluations=<n> agreement=<f> max_disagreement_cells=<d>.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from walker_analysis.stability import basin as B  # noqa: E402
from walker_analysis.stability import poi as P  # noqa: E402
from walker_sim.params import load_params  # noqa: E402

THESIS_EVALUATIONS = 8043          # figure 5.8


class TimedOracle:
    """The section oracle with each evaluation's wall time recorded."""

    def __init__(self, oracle: P.SectionOracle) -> None:
        self.oracle = oracle
        self.wall: list[float] = []

    def __call__(self, point: np.ndarray) -> bool:
        t0 = time.perf_counter()
        ok = self.oracle(point)
        self.wall.append(time.perf_counter() - t0)
        return ok


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--points", type=int, default=2000)
    ap.add_argument("--resolution", type=float, default=1e-4)
    ap.add_argument("--arm-radius", type=float, default=0.15)
    ap.add_argument("--quick", action="store_true", help="resolution 1e-2, 300 points")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if args.quick:
        args.resolution, args.points = 1e-2, min(args.points, 300)
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores", flush=True)
    base = load_params("table5_5")
    target = base.replace(com_distance=0.1422)
    state, support = P.gait_state(target, start=base)
    cycle = P.cycle_at_poi(target, P.point_of_interest(1), state, support)
    t0 = time.perf_counter()
    oracle = P.SectionOracle(cycle)                  # computes the contraction region
    setup = time.perf_counter() - t0
    region = cycle.contraction
    print(f"contraction region: {region.to_dict() if region else None} ({setup:.2f} s)", flush=True)
    timed = TimedOracle(oracle)
    t0 = time.perf_counter()
    edge = B.find_edge(timed, oracle.centre, B.EdgeSettings(resolution=args.resolution, arm_radius=args.arm_radius,
                                                            max_evaluations=30000))
    wall = time.perf_counter() - t0
    early_ms = 1e3 * np.array(timed.wall)
    print(f"(a) basin, early decision: {edge.evaluations} evaluations (thesis: {THESIS_EVALUATIONS}), "
          f"{'closed' if edge.closed else 'OPEN: ' + edge.message}, {wall:.1f} s, per evaluation median "
          f"{np.median(early_ms):.2f} ms, mean {np.mean(early_ms):.2f} ms; area {edge.area():.4f}, "
          f"|dtheta| < pi/2: {edge.area(0.5 * math.pi):.4f} rad^2/s; outcomes {dict(oracle.outcomes)}", flush=True)

    points = np.array(edge.stable_points + edge.unstable_points)
    verdict = np.array([True] * len(edge.stable_points) + [False] * len(edge.unstable_points))
    rng = np.random.default_rng(args.seed)
    pick = rng.choice(len(points), min(args.points, len(points)), replace=False)
    full = P.EvaluationLimits(early_decision=False)
    c = oracle.centre
    full_ms, agree, cells = [], 0, []
    for n, i in enumerate(pick):
        t1 = time.perf_counter()
        out = P.evaluate_offset(cycle, float(points[i, 0] - c[0]), float(points[i, 1] - c[1]), full)
        full_ms.append(1e3 * (time.perf_counter() - t1))
        if out.stable == verdict[i]:
            agree += 1
        else:
            d = B.curve_distance(((points[i] - c) / edge.scale)[None, :],
                                 (np.vstack([edge.edge, edge.edge[:1]]) - c) / edge.scale)[0]
            cells.append(d / (args.resolution * args.arm_radius))
            print(f"    disagreement at {points[i].tolist()}: early {verdict[i]}, full {out.outcome} "
                  f"({out.message}); {cells[-1]:.2f} cells from the edge", flush=True)
        if (n + 1) % 250 == 0:
            print(f"    (b) {n + 1}/{len(pick)} full-length evaluations", file=sys.stderr, flush=True)
    frac = agree / len(pick)
    worst = max(cells, default=0.0)
    print(f"(b) same-run baseline, full length on {len(pick)} of those points: per evaluation median "
          f"{np.median(full_ms):.2f} ms, mean {np.mean(full_ms):.2f} ms (early on all points: median "
          f"{np.median(early_ms):.2f} ms); verdicts agree on {100 * frac:.2f} % (goal >= 99.9 %), "
          f"{len(cells)} disagreements, the farthest {worst:.2f} resolution cells from the edge (goal <= 1)")
    print(f"load average {os.getloadavg()[0]:.1f}")
    print(f"evaluation_median_ms={np.median(early_ms):.3f} full_median_ms={np.median(full_ms):.3f} "
          f"evaluation_mean_ms={np.mean(early_ms):.3f} full_mean_ms={np.mean(full_ms):.3f} basin_wall_s={wall:.2f} evaluations={edge.evaluations} agreement={frac:.5f} "
          f"max_disagreement_cells={worst:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
