#!/usr/bin/env python3
"""Record the verdicts the test/test_basin.py replays: POI 6 at b/l = 35 %, resolution 1e-4, arm 0.15.

The tracer tests (a band narrower than the arm; a step met again after its backtracking) replay the walker's
own verdicts at the points a trace asks for, so that they run in a second. A replayed trace is the same only
as long as the tracer asks for the same points to the last bit: the tracer's arithmetic is machine-independent
(Python floats, math's functions), the walker's evaluation is not (numba and numpy pick code by CPU). So the
recording is made once, on one machine, and replays on any.

    python tools/record_basin_verdicts.py [--out test/data]

writes basin_poi6_b0.1422_1e-4_verdicts.npz (the default settings) and ..._verdicts_loop.npz (band following off,
the trace that meets a step again after backtracking), each with the points, their verdicts and the centre,
and prints what each trace did.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from walker_analysis.stability import basin as B  # noqa: E402
from walker_analysis.stability.basin import poi as P  # noqa: E402
from walker_sim.params import load_params  # noqa: E402

COM_DISTANCE = 0.1422  # b [m]: b/l = 35 %, Table 5.5's walker
POI = 6
SETTINGS = B.EdgeSettings(resolution=1e-4, arm_radius=0.15, max_evaluations=20000)


def record(oracle: P.SectionOracle, settings: B.EdgeSettings, path: Path) -> None:
    t0 = time.perf_counter()
    edge = B.find_edge(oracle, oracle.centre, settings)
    points = np.array(edge.stable_points + edge.unstable_points)
    stable = np.array([True] * len(edge.stable_points) + [False] * len(edge.unstable_points))
    np.savez_compressed(path, points=points, stable=stable, centre=np.asarray(oracle.centre))
    print(
        f"{path.name}: {edge.evaluations} evaluations, {edge.message}, area {edge.area():.4f} rad^2/s, "
        f"guided {edge.guided_events}, loop breaks {edge.loop_breaks}, band crossings {len(edge.band_crossings)} "
        f"({time.perf_counter() - t0:.0f} s)",
        flush=True,
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=ROOT / "test" / "data")
    args = ap.parse_args()
    base = load_params("table5_5")
    target = base.replace(com_distance=COM_DISTANCE)
    state, support = P.gait_state(target, start=base)
    oracle = P.SectionOracle(P.cycle_at_poi(target, P.point_of_interest(POI), state, support))
    stem = f"basin_poi{POI}_b{COM_DISTANCE:.4f}_1e-4_verdicts"
    record(oracle, SETTINGS, args.out / f"{stem}.npz")
    record(
        oracle,
        dataclasses.replace(SETTINGS, protocols=B.protocol_names(without=("band_following",))),
        args.out / f"{stem}_loop.npz",
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
