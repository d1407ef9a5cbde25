"""Benchmark: 60 s of walking (Table 5.1, initial condition 5.1) on the reference path and the fast path.

(a) reference: scipy BDF on a plain-numpy RHS written from (2.10)-(2.13), finite-difference Jacobian;
(b) candidate: scipy LSODA on the compiled RHS + analytic Jacobian (Python solver loop);
(c) fast: compiled Rodas4 with the support state machine inside the loop (walker_sim.hc_integrator).
Prints real-time factors (simulated s per wall s), checks that the step metrics of (c) match (a) to 1e-4
relative, and ends with one line: rtf_reference=<x> rtf_fast=<y> speedup=<y/x>.

    python bench/bench_simulate.py [--duration 60] [--skip-candidates]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from walker_sim.params import load_params
from walker_sim.reference import ReferenceStepper
from walker_sim.simulation import Simulator, simulate


def run_stepper(params, stepper, duration):
    sim = Simulator(params, "hunt_crossley")
    sim._stepper = stepper  # same step bookkeeping, other integrator
    start = time.perf_counter()
    t = 0.0
    while t < duration and sim.fell is None:
        t = min(duration, t + 1.0)
        sim.advance(t)
    return sim, time.perf_counter() - start


def metrics(steps):
    return np.array([[s.step_period, s.step_length, s.hip_velocity] for s in steps])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--skip-candidates", action="store_true", help="skip the LSODA candidate")
    args = ap.parse_args()
    params = load_params("table5_1")
    print(
        f"machine: {os.cpu_count()} cores; one core used; simulated time {args.duration:g} s; "
        f"params {params.name}, IC (5.1)"
    )

    simulate(params, "hunt_crossley", 1.0)  # compile (cached on disk after the first run)
    best = None
    for _ in range(3):
        start = time.perf_counter()
        fast = simulate(params, "hunt_crossley", args.duration)
        wall = time.perf_counter() - start
        best = wall if best is None else min(best, wall)
    rtf_fast = args.duration / best
    print(
        f"fast      Rodas4 compiled loop : {best:8.3f} s wall, rtf {rtf_fast:9.1f}, "
        f"{fast.integrator_steps} steps, {len(fast.steps)} gait steps"
    )

    if not args.skip_candidates:
        stepper = ReferenceStepper(
            params, np.array(params.initial_state_hunt_crossley), rtol=1e-6, method="LSODA", compiled_rhs=True
        )
        cand, wall = run_stepper(params, stepper, args.duration)
        print(
            f"candidate LSODA + compiled RHS  : {wall:8.3f} s wall, rtf {args.duration / wall:9.1f}, "
            f"{stepper.integrator_steps} steps, {len(cand.steps)} gait steps"
        )

    stepper = ReferenceStepper(params, np.array(params.initial_state_hunt_crossley), rtol=1e-8)
    ref, wall_ref = run_stepper(params, stepper, args.duration)
    rtf_ref = args.duration / wall_ref
    print(
        f"reference BDF + numpy RHS       : {wall_ref:8.3f} s wall, rtf {rtf_ref:9.1f}, "
        f"{stepper.integrator_steps} steps, {len(ref.steps)} gait steps"
    )

    n = min(len(ref.steps), len(fast.steps))
    a, b = metrics(ref.steps[:n]), metrics(fast.steps[:n])
    rel = np.abs(a - b) / np.abs(a)
    ok = n > 0 and len(ref.steps) == len(fast.steps) and rel.max() < 1e-4
    print(
        f"step metrics fast vs reference over {n} steps: max relative difference period {rel[:, 0].max():.2e}, "
        f"length {rel[:, 1].max():.2e}, hip velocity {rel[:, 2].max():.2e} -> {'OK' if ok else 'MISMATCH'} (goal < 1e-4)"
    )
    last = fast.steps[-1]
    print(
        f"gait at the end: period {last.step_period:.5f} s, length {last.step_length:.5f} m, "
        f"hip velocity {last.hip_velocity:.5f} m/s"
    )
    print(f"rtf_reference={rtf_ref:.2f} rtf_fast={rtf_fast:.1f} speedup={rtf_fast / rtf_ref:.1f}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
