"""Benchmark: wall time of the Lyapunov spectrum (Benettin, thesis 4.2) per simulated second, extrapolated to
the thesis's 8450 s run (table 5.4; the thesis needed about a month), and the limit-cycle route.

In one run, on the Table 5.1 gait:
(a) Benettin, adaptive Gram-Schmidt pieces on nine columns, the tenth exponent by Liouville (the default);
(b) baseline: the same with all ten columns by Gram-Schmidt pieces (the slower alternative);
(b') Benettin with the thesis's fixed re-orthonormalisation interval (5 ms), cheaper but capped;
(c) Floquet: fixed point by Newton shooting + all multipliers (variational monodromy + product QR);
(d) baseline: the one-step monodromy by central finite differences of the Poincare map (18 maps).
Goal: the 8450 s run in <= 8 min. Wall time is what a researcher waits; on a shared machine
the CPU time of the process is printed next to it (what the run costs when it has a core to itself).
Ends with one line: lyapunov_s_per_sim_s=<x> extrapolated_8450s_min=<y> cpu_extrapolated_8450s_min=<c>
baseline_8450s_min=<b> speedup=<a vs b> goal_min=8 cycle_s=<z>.

    python bench/bench_lyapunov.py [--duration 20]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from walker_analysis.stability.cycle import limit_cycle as lc
from walker_analysis.stability.lyapunov import benettin as ly
from walker_sim.params import load_params

GOAL_MIN = 8.0  # goal: the thesis's 8450 s run in <= 8 min


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="simulated s per Benettin run")
    args = ap.parse_args()
    params = load_params("table5_1")
    print(f"machine: {os.cpu_count()} cores, one used; params {params.name}; Benettin over {args.duration:g} s")
    ic = np.array(params.initial_state_hunt_crossley)
    lc.find_limit_cycle(params, ic)  # compile (cached on disk afterwards)
    ly.lyapunov_spectrum(params, ic, 0.5)

    t0 = time.perf_counter()
    outcome = lc.find_limit_cycle(params, ic)
    cycle_s = time.perf_counter() - t0
    c = outcome.cycle
    if c is None:
        raise SystemExit(f"bench_lyapunov: no limit cycle for {params.name}: {outcome.message}")
    print(
        f"(c) cycle + all multipliers: {cycle_s:.2f} s wall ({len(c.newton) - 1} Newton steps); "
        f"exponents " + ", ".join(f"{v:.5g}" for v in c.floquet_exponents)
    )

    settings = lc.CycleSettings()
    t0 = time.perf_counter()
    lc.step_map(params, c.fixed_point, settings)
    var_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    fd = np.zeros((10, 10))
    for j in range(1, 10):
        e = np.zeros(10)
        e[j] = 1e-4 * lc.STATE_SCALE[j]
        fd[:, j] = (
            lc.step_map(params, c.fixed_point + e, settings, with_variational=False).end
            - lc.step_map(params, c.fixed_point - e, settings, with_variational=False).end
        ) / (2 * e[j])
    fd_s = time.perf_counter() - t0
    mu_fd = np.sort(np.abs(np.linalg.eigvals(fd[1:, 1:])))[::-1]
    print(
        f"(d) one-step Jacobian: variational {var_s:.3f} s, finite differences {fd_s:.3f} s "
        f"({fd_s / var_s:.1f}x); FD resolves |mu| down to ~{mu_fd[4]:.1e} only "
        f"(variational + product QR: exp({c.floquet_exponents[-1] * c.period:.3g}))"
    )

    t0, c0 = time.perf_counter(), time.process_time()
    run = ly.lyapunov_spectrum(params, c.fixed_point, args.duration, (0, True))
    a_s, a_cpu = time.perf_counter() - t0, time.process_time() - c0
    t0, c0 = time.perf_counter(), time.process_time()
    full = ly.lyapunov_spectrum(
        params, c.fixed_point, args.duration, (0, True), ly.LyapunovSettings(liouville_last=False)
    )
    f_s, f_cpu = time.perf_counter() - t0, time.process_time() - c0
    t0 = time.perf_counter()
    capped = ly.lyapunov_spectrum(
        params, c.fixed_point, args.duration, (0, True), ly.LyapunovSettings(reorth_interval=0.005)
    )
    cap_s = time.perf_counter() - t0
    per = a_s / args.duration
    per_cpu = a_cpu / args.duration
    print(
        f"(a) Benettin adaptive: {per * 1e3:.1f} ms per simulated s -> 8450 s in {per * 8450 / 60:.1f} min "
        f"(CPU {per_cpu * 1e3:.1f} ms -> {per_cpu * 8450 / 60:.1f} min; goal <= {GOAL_MIN:g} min); "
        f"{run.reorthonormalisations / args.duration:.0f} Gram-Schmidt per s; λ9, λ10 = "
        f"{run.exponents[8]:.4g}, {run.exponents[9]:.4g}"
    )
    deviation = np.max(np.abs(run.exponents[1:] - full.exponents[1:]) / np.maximum(np.abs(full.exponents[1:]), 1e-3))
    print(
        f"(b) baseline, all ten by Gram-Schmidt: {f_s / args.duration * 1e3:.1f} ms per simulated s -> 8450 s in "
        f"{f_s / args.duration * 8450 / 60:.1f} min (CPU {f_cpu / args.duration * 8450 / 60:.1f} min), "
        f"{full.reorthonormalisations / args.duration:.0f} Gram-Schmidt per s; (a) is {f_s / a_s:.2f}x faster; "
        f"largest relative difference of λ2..λ10 between (a) and (b) {deviation:.1e} (their 1/t start transient)"
    )
    print(
        f"(b') Benettin fixed 5 ms: {cap_s / args.duration * 1e3:.1f} ms per simulated s -> 8450 s in "
        f"{cap_s / args.duration * 8450 / 60:.1f} min; λ9, λ10 = {capped.exponents[8]:.4g}, "
        f"{capped.exponents[9]:.4g} (capped near ln(eps)/5 ms = {np.log(np.finfo(float).eps) / 0.005:.0f})"
    )
    print(f"load average {os.getloadavg()[0]:.2f}" if hasattr(os, "getloadavg") else "load average unknown")
    print(
        f"lyapunov_s_per_sim_s={per:.4f} extrapolated_8450s_min={per * 8450 / 60:.2f} "
        f"cpu_extrapolated_8450s_min={per_cpu * 8450 / 60:.2f} "
        f"baseline_8450s_min={f_s / args.duration * 8450 / 60:.2f} speedup={f_s / a_s:.2f} "
        f"goal_min={GOAL_MIN:g} cycle_s={cycle_s:.2f}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
