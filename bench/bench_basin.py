"""Benchmark: one basin of attraction (thesis 5.5.2, figure 5.8) and the speed-up of a sweep on 2 workers.

(a) one basin by the BoA edge algorithm: POI 1, b/l = 0.35 (Table 5.5), relative angular error 1e-4 --
    wall time and evaluations (goal: <= 5 min on this machine, <= 8043 evaluations: the thesis's count);
(b) the baseline measured in the same run: an N x N grid search over the edge's bounding box (the thesis's
    figure 5.8 grid had 6282 points; default N = 80, 6400 points), its wall time and agreement with (a);
(c) a small sweep (--sweep-pois at b/l = 0.35, coarse) through the study runner on 1 and on 2 local workers:
    the speed-up.

    python bench/bench_basin.py [--resolution 1e-4] [--grid 80] [--skip-grid] [--skip-sweep]

Ends with one line: basin_wall_s=<a> evaluations=<n> grid_wall_s=<b> speedup_2_workers=<c>.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from walker_analysis.stability.basin_cli import basin_payload, evaluate_basin, run_grid  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--poi", type=int, default=1)
    ap.add_argument("--resolution", type=float, default=1e-4)
    ap.add_argument("--arm-radius", type=float, default=0.15)
    ap.add_argument("--grid", type=int, default=80)
    ap.add_argument("--skip-grid", action="store_true")
    ap.add_argument("--skip-sweep", action="store_true")
    ap.add_argument("--sweep-pois", type=int, nargs="*", default=[5, 6, 7, 8])
    ap.add_argument("--sweep-resolution", type=float, default=1e-2)
    ap.add_argument("--sweep-arm-radius", type=float, default=0.2)
    args = ap.parse_args()

    payload = basin_payload("table5_5", 0.1422, args.poi, resolution=args.resolution, arm_radius=args.arm_radius,
                            max_evaluations=30000)
    t0 = time.perf_counter()
    basin = evaluate_basin(payload)
    basin_wall = time.perf_counter() - t0
    n_eval = basin.get("evaluations", 0)
    print(f"(a) edge algorithm POI {args.poi} b/l=0.35 res={args.resolution:g} arm={args.arm_radius:g}: "
          f"{basin['outcome']} {n_eval} evaluations, {basin.get('edge_points')} edge points, {basin_wall:.1f} s "
          f"({1e3 * basin_wall / max(n_eval, 1):.1f} ms/evaluation), area {basin.get('area', float('nan')):.4g}, "
          f"area(|dtheta|<pi/2) {basin.get('area_half_pi', float('nan')):.4g} rad^2/s; "
          f"thesis: 8043 evaluations; goal <= 300 s: {'met' if basin_wall <= 300 else 'MISSED'}")
    grid_wall = float("nan")
    if not args.skip_grid and basin["outcome"] == "ok":
        grid = run_grid(payload, np.array(basin["edge"]), args.grid)
        grid_wall = grid["wall_s"]
        print(f"(b) grid {args.grid}x{args.grid}: {grid['evaluations']} evaluations, {grid_wall:.1f} s "
              f"({1e3 * grid_wall / grid['evaluations']:.1f} ms/evaluation); agrees with the edge on "
              f"{100 * grid['agreement']:.2f} % of the points; grid area {grid['area_cells']:.4g} rad^2/s "
              f"(thesis grid: 6282 points)")
    speedup = float("nan")
    if not args.skip_sweep:
        from walker_analysis.stability.runner import Task, run_study
        tasks = [Task(f"poi{k}", basin_payload("table5_5", 0.1422, k, resolution=args.sweep_resolution,
                                               arm_radius=args.sweep_arm_radius)) for k in args.sweep_pois]
        walls = {}
        with tempfile.TemporaryDirectory() as tmp:
            for workers in (1, 2):
                t0 = time.perf_counter()
                res = run_study(evaluate_basin, tasks, Path(tmp) / f"w{workers}.jsonl", workers=workers,
                                progress=False, study="bench_basin")
                walls[workers] = time.perf_counter() - t0
                evals = sum(r.get("evaluations", 0) for r in res.values())
                print(f"(c) sweep of {len(tasks)} basins on {workers} worker(s): {walls[workers]:.1f} s, "
                      f"{evals} evaluations, outcomes {[r['outcome'] for r in res.values()]}")
        speedup = walls[1] / walls[2]
        print(f"    speed-up 1 -> 2 workers: {speedup:.2f}x (os.cpu_count() = {os.cpu_count()})")
    print(f"basin_wall_s={basin_wall:.1f} evaluations={n_eval} grid_wall_s={grid_wall:.1f} "
          f"speedup_2_workers={speedup:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
