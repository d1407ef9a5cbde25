"""Benchmark: one basin of attraction (thesis 5.5.2, figure 5.8) and the speed-up of a sweep on 2 workers.

(a) one basin by the BoA edge algorithm: POI 1, b/l = 0.35 (Table 5.5), relative angular error 1e-4 --
    wall time and evaluations (goal: <= 5 min on this machine, <= 8043 evaluations: the thesis's count);
(b) the baseline measured in the same run: an N x N grid search over the edge's bounding box (the thesis's
    figure 5.8 grid had 6282 points; default N = 80, 6400 points), its wall time and agreement with (a);
(c) a small sweep (--sweep-pois at b/l = 0.35, coarse) through the study runner on 1 and on 2 local workers:
    the speed-up;
(d) model-free, seconds: the edge algorithm on the test curves of test/test_basin.py (the thesis's (4.21)-(4.22)
    and the tongue curves: spikes/notches as wide as the arm and half of it) at 1e-2 and 1e-4, next
    to the grid baseline: a grid of spacing arm/2 over the curve's bounding box (just fine enough to see each
    tongue once), its evaluations and agreement with the edge; the edge's largest distance to the curve (in
    units of resolution x arm) and the largest distance of a tongue as wide as the arm from the trace;
(e) model-free: bands thinner than the arm (basin_shapes.ThinBand) traced out and back with the set arm (the
    baseline) and strode along (the band stride protocol): evaluations, the band's area error, the edge points' distance.

    python bench/bench_basin.py [--resolution 1e-4] [--grid 80] [--skip-grid] [--skip-sweep] [--curves-only]

Ends with one line: basin_wall_s=<a> evaluations=<n> grid_wall_s=<b> speedup_2_workers=<c>.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from walker_analysis.stability import basin as B  # noqa: E402
from walker_analysis.stability.basin.study import basin_payload, evaluate_basin, run_grid  # noqa: E402
from walker_analysis.testing import basin_shapes as S  # noqa: E402


def bench_curves() -> None:
    print("(d) test curves: edge evaluations next to a grid of spacing arm/2 (oracle: exact, model-free)")
    # (name, oracle (a test curve; tongue_points where ``wide`` names tongues), curve, arm, scale, wide)
    cases: list[tuple[str, Any, np.ndarray, float, tuple[float, float] | None, tuple[int, ...]]] = [
        ("thesis (4.21)-(4.22), default scale", S.InsideCurve(S.test_curve()), S.test_curve(n=200001), 0.1, None, ())
    ]
    for arm in (0.08, 0.04):
        for c in (0.0, 0.77):
            shape = S.TongueCurve.spikes_and_notches(arm, c)
            cases.append((f"tongues c={c:g}", shape, shape.curve(), arm, (1.0, 1.0), (0, 2, 4, 6)))
    for name, oracle, curve, arm, scale, wide in cases:
        for res in (1e-2, 1e-4):
            edge = B.find_edge(oracle, (0.0, 0.0), B.EdgeSettings(resolution=res, arm_radius=arm), scale=scale)
            sc = edge.scale
            lo, hi = curve.min(axis=0), curve.max(axis=0)
            axes = [np.arange(lo[i], hi[i] + 0.5 * arm * sc[i], 0.5 * arm * sc[i]) for i in (0, 1)]
            grid = B.grid_search(oracle, axes[0], axes[1])
            err = np.max(S.curve_distance(edge.edge / sc, curve / sc)) / (res * arm)
            gap = max((S.trace_gap(oracle.tongue_points(k), edge.edge) / arm for k in wide), default=float("nan"))
            print(
                f"    {name:36s} arm={arm:<5g} res={res:<6g} edge {edge.evaluations:5d} evaluations "
                f"(reverse {edge.reverse_events}, backtrack {edge.backtrack_events}); grid {grid.evaluations:6d} "
                f"evaluations, agreement {100 * B.grid_agreement(edge, grid):.2f} %; max edge distance "
                f"{err:.2f} x res x arm; widest tongue's gap to the trace {gap:.2f} arm; area error "
                f"{edge.area() / B.polygon_area(curve) - 1:+.1e}"
            )


def bench_thin_bands() -> None:
    print(
        "(e) bands thinner than the arm (basin_shapes.ThinBand, arm 0.15): the set arm out and back (baseline) "
        "against the band stride protocol"
    )
    shapes = [
        ("R 300, L 100, w 0.004", S.ThinBand(width=0.004, wobble=0.0, bend_radius=300.0, length=100.0)),
        ("R 30, L 25, w 0.004 +-50 %", S.ThinBand(width=0.004)),
        ("R 300, L 100, w 0.008 +-50 %", S.ThinBand(width=0.008, bend_radius=300.0, length=100.0)),
        ("R 30, L 25, w 0.05 +-50 %", S.ThinBand(width=0.05)),
    ]
    for name, shape in shapes:
        s = np.linspace(0.0, shape.length, 400001)
        phi = 0.5 * np.pi - s / shape.bend_radius
        w = shape.band_width(s) * (shape.bend_centre[0] + shape.bend_radius * np.cos(phi) > 6.0)
        truth = float(np.sum(0.5 * (w[1:] + w[:-1]) * np.diff(s)))
        for res in (1e-3, 1e-4):
            row = []
            for stride in (False, True):
                settings = B.EdgeSettings(
                    resolution=res,
                    arm_radius=0.15,
                    max_evaluations=60000,
                    max_points=20000,
                    protocols=B.protocol_names(using=("band_stride",) if stride else ()),
                )
                t0 = time.perf_counter()
                edge = B.find_edge(shape, (0.0, 0.0), settings, scale=(1.0, 1.0))
                wall = time.perf_counter() - t0
                thin = edge.area() - edge.area(6.0)
                row.append(
                    f"{'stride' if stride else 'set arm'} {edge.evaluations:5d} evaluations "
                    f"{len(edge.edge):5d} points ({edge.band_stations} stations, {wall:.2f} s), band area "
                    f"error {thin / truth - 1:+.2%}, max edge distance "
                    f"{np.max(shape.edge_distance(edge.edge)) / (res * 0.15):.2f} x res x arm"
                )
            print(f"    {name:28s} res={res:<6g} " + " | ".join(row))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--poi", type=int, default=1)
    ap.add_argument("--com", type=float, default=0.1422, help="CoM distance b [m] of (a) and (b) (default b/l 0.35)")
    ap.add_argument("--resolution", type=float, default=1e-4)
    ap.add_argument("--arm-radius", type=float, default=0.15)
    ap.add_argument("--grid", type=int, default=80)
    ap.add_argument("--skip-grid", action="store_true")
    ap.add_argument("--skip-sweep", action="store_true")
    ap.add_argument("--sweep-pois", type=int, nargs="*", default=[5, 6, 7, 8])
    ap.add_argument("--sweep-resolution", type=float, default=1e-2)
    ap.add_argument("--sweep-arm-radius", type=float, default=0.2)
    ap.add_argument("--curves-only", action="store_true", help="only (d), the model-free test curves")
    args = ap.parse_args()
    bench_curves()
    bench_thin_bands()
    if args.curves_only:
        return 0

    payload = basin_payload(
        "table5_5", args.com, args.poi, resolution=args.resolution, arm_radius=args.arm_radius, max_evaluations=30000
    )
    t0 = time.perf_counter()
    basin = evaluate_basin(payload)
    basin_wall = time.perf_counter() - t0
    n_eval = basin.get("evaluations", 0)
    print(
        f"(a) edge algorithm POI {args.poi} b/l={basin['com_fraction']:.2f} res={args.resolution:g} "
        f"arm={args.arm_radius:g}: "
        f"{basin['outcome']} {n_eval} evaluations, {basin.get('edge_points')} edge points, {basin_wall:.1f} s "
        f"({1e3 * basin_wall / max(n_eval, 1):.1f} ms/evaluation), area {basin.get('area', float('nan')):.5g}, "
        f"area(|dtheta|<pi/2) {basin.get('area_half_pi', float('nan')):.5g} rad^2/s; reverse "
        f"{basin.get('reverse_events')}, sweep {basin.get('sweep_events')}, backtrack {basin.get('backtrack_events')}; "
        f"thesis: 8043 evaluations; goal <= 300 s: {'met' if basin_wall <= 300 else 'MISSED'}"
    )
    grid_wall = float("nan")
    if not args.skip_grid and basin["outcome"] == "ok":
        grid = run_grid(payload, np.array(basin["edge"]), args.grid)
        grid_wall = grid["wall_s"]
        print(
            f"(b) grid {args.grid}x{args.grid}: {grid['evaluations']} evaluations (edge: {n_eval}), {grid_wall:.1f} s "
            f"({1e3 * grid_wall / grid['evaluations']:.1f} ms/evaluation); agrees with the edge on "
            f"{100 * grid['agreement']:.2f} % of the points; grid area {grid['area_cells']:.4g} rad^2/s "
            f"(thesis grid: 6282 points)"
        )
    speedup = float("nan")
    if not args.skip_sweep:
        from walker_analysis.stability.runner import Task, run_study

        tasks = [
            Task(
                f"poi{k}",
                basin_payload(
                    "table5_5", 0.1422, k, resolution=args.sweep_resolution, arm_radius=args.sweep_arm_radius
                ),
            )
            for k in args.sweep_pois
        ]
        walls = {}
        with tempfile.TemporaryDirectory() as tmp:
            for workers in (1, 2):
                t0 = time.perf_counter()
                res = run_study(
                    evaluate_basin,
                    tasks,
                    Path(tmp) / f"w{workers}.jsonl",
                    workers=workers,
                    progress=False,
                    study="bench_basin",
                )
                walls[workers] = time.perf_counter() - t0
                evals = sum(r.get("evaluations", 0) for r in res.values())
                print(
                    f"(c) sweep of {len(tasks)} basins on {workers} worker(s): {walls[workers]:.1f} s, "
                    f"{evals} evaluations, outcomes {[r['outcome'] for r in res.values()]}"
                )
        speedup = walls[1] / walls[2]
        print(f"    speed-up 1 -> 2 workers: {speedup:.2f}x (os.cpu_count() = {os.cpu_count()})")
    print(
        f"basin_wall_s={basin_wall:.1f} evaluations={n_eval} grid_wall_s={grid_wall:.1f} "
        f"speedup_2_workers={speedup:.2f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
