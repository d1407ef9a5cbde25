"""Compile (or load) every ``cache=True`` numba entry point once, so that the first study or trial after
``make setup`` does not compile (goal: a first ``walker-stability cycle`` in <= 10 s).

Runs the smallest real workloads through the public entry points, with the argument types production uses
(numba compiles per signature, so a toy call with other types would not help):
  simulator (both models), heel-strike detector, limit cycle + Floquet (variational MODE_PHI, product QR;
  the POI sections take the same signature), Benettin (MODE_BENETTIN). Called by tools/setup_env.sh, which skips it when the compiled
  sources are unchanged; running it again only loads the cache. Exit 0, or 1 with the failing step named.

    python tools/warm_numba_cache.py
"""

from __future__ import annotations

import sys
import time


def main() -> int:
    import numpy as np

    from walker_analysis.gait.heel_strike import warm_up
    from walker_analysis.stability.cycle import limit_cycle as lc
    from walker_analysis.stability.lyapunov import benettin as ly
    from walker_sim.params import load_params
    from walker_sim.simulation import simulate

    params = load_params("table5_1")
    ic = np.array(params.initial_state_hunt_crossley)
    steps = (
        ("simulator, Hunt-Crossley model", lambda: simulate(params, "hunt_crossley", 0.2)),
        ("simulator, impact model", lambda: simulate(params, "impact", 0.2)),
        ("heel-strike detector", warm_up),
        ("limit cycle + Floquet multipliers", lambda: lc.find_limit_cycle(params, ic)),
        ("Lyapunov spectrum (Benettin)", lambda: ly.lyapunov_spectrum(params, ic, 0.05)),
    )
    start = time.perf_counter()
    for name, run in steps:
        t0 = time.perf_counter()
        try:
            run()
        except Exception as exc:  # noqa: BLE001 -- name the step, then fail
            print(f"warm_numba_cache: {name}: {type(exc).__name__}: {exc}", file=sys.stderr)
            return 1
        print(f"[warm_numba_cache] {name}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    print(f"[warm_numba_cache] done in {time.perf_counter() - start:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
