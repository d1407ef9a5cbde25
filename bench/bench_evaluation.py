"""Benchmark: the cost of one stability evaluation and the early decision.

On the figure 5.8 case (POI 1, b/l = 0.35, Table 5.5, resolution 1e-4, arm 0.15):

(a) the basin traced with the default oracle (crossings in the compiled loop, early decision): wall time,
    evaluations (next to the thesis's 8043), median / mean wall time per evaluation;
(a') where the region's modal norm has scaled modes, the same trace with the region in the plain modal norm, its
    wall time and per-evaluation cost;
(b) the same-run baseline: ``--points`` (default 2000) of the points (a) evaluated, drawn at random, judged again
    by the reference evaluation (``poi.REFERENCE_LIMITS``: full length, crossings from samples, rtol 1e-6 -- the
    verdict of docs/results/figure_5_8): its median / mean wall time, and
    the agreement of the verdicts, with each disagreement's distance from the traced edge in resolution cells
    (resolution x arm in the scaled plane);
(c) how well the reference itself is defined on those points: ``--converged`` of them (default 1000) judged by
    the reference integrated at rtol 1e-8 (the same agreement figures). The tracer's points all lie within a few
    cells of the edge, where a verdict depends on the integration error;
(d) ``--grid`` points (default 2000) uniform over the basin's bounding box (the figure 5.8 grid check): default
    oracle against the reference, the agreement and the disagreements' distances.

    python bench/bench_evaluation.py [--points 2000] [--converged 1000] [--grid 2000] [--resolution 1e-4] [--quick]

``--quick``: resolution 1e-2, 300 / 200 / 300 points (about a minute). Ends with one line:
evaluation_median_ms=<a> full_median_ms=<b> evaluation_mean_ms, full_mean_ms, basin_wall_s=<c> evaluations=<n>
plain_median_ms, plain_basin_wall_s (nan where (a') did not run)
agreement=<f> max_disagreement_cells=<d> converged_agreement, grid_agreement, grid_max_disagreement_cells.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from machine_info import describe  # noqa: E402

from walker_analysis.stability import basin as B  # noqa: E402
from walker_analysis.stability.basin import poi as P  # noqa: E402
from walker_analysis.testing import basin_shapes as S  # noqa: E402
from walker_sim.params import load_params  # noqa: E402

THESIS_EVALUATIONS = 8043  # figure 5.8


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


def judge(
    cycle: P.CycleAtPOI, centre: np.ndarray, points: np.ndarray, limits: P.EvaluationLimits
) -> tuple[np.ndarray, np.ndarray]:
    """Verdicts and wall times [ms] of ``points`` (absolute) under ``limits``."""
    verdicts, wall = [], []
    for n, p in enumerate(points):
        t0 = time.perf_counter()
        verdicts.append(P.evaluate_offset(cycle, float(p[0] - centre[0]), float(p[1] - centre[1]), limits).stable)
        wall.append(1e3 * (time.perf_counter() - t0))
        if (n + 1) % 500 == 0:
            print(f"    {n + 1}/{len(points)}", file=sys.stderr, flush=True)
    return np.array(verdicts), np.array(wall)


def trace(oracle: P.SectionOracle, resolution: float, arm_radius: float) -> tuple[B.EdgeResult, float, np.ndarray]:
    """The basin traced with ``oracle``: the edge, the wall time [s] and each evaluation's wall time [ms]."""
    timed = TimedOracle(oracle)
    t0 = time.perf_counter()
    edge = B.find_edge(
        timed, oracle.centre, B.EdgeSettings(resolution=resolution, arm_radius=arm_radius, max_evaluations=30000)
    )
    return edge, time.perf_counter() - t0, 1e3 * np.array(timed.wall)


def tracer_points(edge: B.EdgeResult) -> tuple[np.ndarray, np.ndarray]:
    """The points the trace evaluated, and its verdicts on them."""
    return (
        np.array(edge.stable_points + edge.unstable_points),
        np.array([True] * len(edge.stable_points) + [False] * len(edge.unstable_points)),
    )


def uniform_points(edge: B.EdgeResult, rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` points uniform over the traced edge's bounding box."""
    lo, hi = edge.edge.min(axis=0), edge.edge.max(axis=0)
    return lo + (hi - lo) * rng.random((n, 2))


def judge_tracer_sample(
    cycle: P.CycleAtPOI,
    oracle: P.SectionOracle,
    edge: B.EdgeResult,
    rng: np.random.Generator,
    n: int,
    baseline: P.EvaluationLimits,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Up to ``n`` of the points the trace evaluated, drawn without replacement, judged again with ``baseline``:
    (the points, the trace's verdicts on them, the baseline's verdicts, its wall times [ms])."""
    points, verdict = tracer_points(edge)
    pick = rng.choice(len(points), min(n, len(points)), replace=False)
    ref, ref_ms = judge(cycle, oracle.centre, points[pick], baseline)
    return points[pick], verdict[pick], ref, ref_ms


def check_uniform(
    cycle: P.CycleAtPOI,
    centre: np.ndarray,
    edge: B.EdgeResult,
    rng: np.random.Generator,
    n: int,
    limits: P.EvaluationLimits,
    baseline: P.EvaluationLimits,
    cell: float,
    label: str,
) -> tuple[float, np.ndarray]:
    """``n`` points uniform over the edge's box judged with ``limits`` and ``baseline``: (agreement, the
    disagreements' distances from the edge in cells), reported under ``label``."""
    grid_points = uniform_points(edge, rng, n)
    grid_ref, _ = judge(cycle, centre, grid_points, baseline)
    grid_new, _ = judge(cycle, centre, grid_points, limits)
    grid_cells = disagreement_cells(edge, grid_points, grid_new, grid_ref, cell)
    return report(
        f"(d) default oracle vs {label}, {n} points uniform over the bounding box "
        f"({100 * np.mean(grid_ref):.1f} % stable)",
        grid_new,
        grid_ref,
        grid_cells,
    ), grid_cells


def disagreement_cells(edge: B.EdgeResult, points: np.ndarray, a: np.ndarray, b: np.ndarray, cell: float) -> np.ndarray:
    """Distances from the traced edge, in cells, of the points where verdicts a and b differ."""
    bad = points[a != b]
    if not len(bad):
        return np.zeros(0)
    closed = (np.vstack([edge.edge, edge.edge[:1]]) - edge.centre) / edge.scale
    return S.curve_distance((bad - edge.centre) / edge.scale, closed) / cell


def report(name: str, a: np.ndarray, b: np.ndarray, cells: np.ndarray) -> float:
    frac = float(np.mean(a == b))
    print(
        f"{name}: verdicts agree on {100 * frac:.2f} % of {len(a)} (goal >= 99.9 %), {len(cells)} disagreements"
        + (
            f": {int(np.sum(cells <= 1.0))} within one cell of the edge, median {np.median(cells):.2f}, farthest "
            f"{cells.max():.2f} cells"
            if len(cells)
            else ""
        ),
        flush=True,
    )
    return frac


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--points", type=int, default=2000)
    ap.add_argument("--converged", type=int, default=1000)
    ap.add_argument("--grid", type=int, default=2000)
    ap.add_argument("--resolution", type=float, default=1e-4)
    ap.add_argument("--arm-radius", type=float, default=0.15)
    ap.add_argument("--quick", action="store_true", help="resolution 1e-2, 300 / 200 / 300 points")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rtol", type=float, default=P.EvaluationLimits().rtol, help="the oracle's integrator rtol")
    ap.add_argument("--method", choices=P.EVALUATION_METHODS, default=P.EvaluationLimits().method)
    ap.add_argument("--full-length", action="store_true", help="the oracle without the early decision")
    args = ap.parse_args()
    if args.quick:
        args.resolution = 1e-2
        args.points, args.converged, args.grid = min(args.points, 300), min(args.converged, 200), min(args.grid, 300)
    print(f"{describe()}; load average {os.getloadavg()[0]:.1f}", flush=True)
    base = load_params("table5_5")
    target = base.replace(com_distance=0.1422)
    state, support = P.gait_state(target, start=base)
    cycle = P.cycle_at_poi(target, P.point_of_interest(1), state, support)
    limits = P.EvaluationLimits(rtol=args.rtol, method=args.method, early_decision=not args.full_length)
    print(f"oracle: {limits}", flush=True)
    t0 = time.perf_counter()
    oracle = P.SectionOracle(cycle, limits)  # computes the contraction region
    setup = time.perf_counter() - t0
    region = cycle.contraction
    print(f"contraction region: {region.to_dict() if region else None} ({setup:.2f} s)", flush=True)
    edge, wall, early_ms = trace(oracle, args.resolution, args.arm_radius)
    print(
        f"(a) basin, default oracle: {edge.evaluations} evaluations (thesis: {THESIS_EVALUATIONS}), "
        f"{'closed' if edge.closed else 'OPEN: ' + edge.message}, {wall:.1f} s (+ {setup:.1f} s region), per "
        f"evaluation median {np.median(early_ms):.2f} ms, mean {np.mean(early_ms):.2f} ms; area {edge.area():.4f}, "
        f"|dtheta| < pi/2: {edge.area(0.5 * math.pi):.4f} rad^2/s; outcomes {dict(oracle.outcomes)}",
        flush=True,
    )

    plain_ms, plain_wall = np.full(1, math.nan), math.nan
    if region is not None and region.also is not None:
        # the same-run baseline of the scaled modal norm: its plain modal norm's region alone
        kept = cycle.contraction
        cycle.contraction = region.also
        plain, plain_wall, plain_ms = trace(P.SectionOracle(cycle, limits), args.resolution, args.arm_radius)
        print(
            f"(a') the same basin, the region in the plain modal norm (radius {cycle.contraction.radius:.4f}): "
            f"{plain.evaluations} evaluations, {plain_wall:.1f} s, per evaluation median {np.median(plain_ms):.2f} "
            f"ms, mean {np.mean(plain_ms):.2f} ms; area {plain.area():.4f}",
            flush=True,
        )
        cycle.contraction = kept

    c = oracle.centre
    cell = args.resolution * args.arm_radius
    rng = np.random.default_rng(args.seed)
    picked, verdict, ref, ref_ms = judge_tracer_sample(cycle, oracle, edge, rng, args.points, P.REFERENCE_LIMITS)
    print(
        f"(b) same-run baseline, the reference evaluation on {len(picked)} of those points: per evaluation median "
        f"{np.median(ref_ms):.2f} ms, mean {np.mean(ref_ms):.2f} ms (default oracle on all: median "
        f"{np.median(early_ms):.2f} ms, mean {np.mean(early_ms):.2f} ms)",
        flush=True,
    )
    cells = disagreement_cells(edge, picked, verdict, ref, cell)
    agreement = report("(b) default oracle vs the reference, the tracer's points", verdict, ref, cells)

    sub = min(args.converged, len(picked))
    conv, _ = judge(cycle, c, picked[:sub], dataclasses.replace(P.REFERENCE_LIMITS, rtol=1e-8))
    conv_cells = disagreement_cells(edge, picked[:sub], conv, ref[:sub], cell)
    converged = report("(c) the reference at rtol 1e-8 vs at 1e-6, the same points", conv, ref[:sub], conv_cells)
    oracle_conv = disagreement_cells(edge, picked[:sub], verdict[:sub], conv, cell)
    report("(c) default oracle vs the reference at rtol 1e-8", verdict[:sub], conv, oracle_conv)

    grid, grid_cells = check_uniform(cycle, c, edge, rng, args.grid, limits, P.REFERENCE_LIMITS, cell, "the reference")
    print(f"load average {os.getloadavg()[0]:.1f}")
    print(
        f"evaluation_median_ms={np.median(early_ms):.3f} full_median_ms={np.median(ref_ms):.3f} "
        f"evaluation_mean_ms={np.mean(early_ms):.3f} full_mean_ms={np.mean(ref_ms):.3f} basin_wall_s={wall:.2f} "
        f"evaluations={edge.evaluations} plain_median_ms={np.median(plain_ms):.3f} plain_basin_wall_s={plain_wall:.2f} "
        f"agreement={agreement:.5f} "
        f"max_disagreement_cells={cells.max() if len(cells) else 0.0:.3f} converged_agreement={converged:.5f} "
        f"grid_agreement={grid:.5f} grid_max_disagreement_cells={grid_cells.max() if len(grid_cells) else 0.0:.3f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
