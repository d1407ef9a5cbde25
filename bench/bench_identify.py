"""Speed of walker-identify: 20 s of trial at 1 kHz (the emulated Q8, the kd x2 walker of the recovery study),
5 free parameters (kd, ks, mu_s, mu_k, gamma), no profiles, beside one plain simulation of the same span.

    python bench/bench_identify.py [--walk 22] [--duration 20]

Prints the wall time of the fit (its stages), the least-squares evaluations and Jacobians, the segment
simulations and what they amount to in whole-trial simulations, the cost of one residual evaluation and of one
Jacobian, and the plain simulation (walker_sim.simulation.simulate of the true walker over the same span at
1 kHz output, rtol 1e-6 as the simulator runs, and at the fit's rtol 1e-8). The goal: the fit in <= 120 s on
this machine's 2 cores. The load average is printed with it: the machine is shared.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from machine_info import describe  # noqa: E402

from walker_analysis.identification.data import DataSettings, load_steps  # noqa: E402
from walker_analysis.identification.fit import FitSettings, run_fit  # noqa: E402
from walker_analysis.identification.parameters import DEFAULT_FREE, ParameterMap  # noqa: E402
from walker_analysis.identification.shooting import ShootingProblem  # noqa: E402
from walker_analysis.testing.identification_trials import PERTURBATIONS, perturbed, write_trial  # noqa: E402
from walker_sim.params import load_params  # noqa: E402
from walker_sim.simulation import simulate  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--walk", type=float, default=22.0, help="s of walking recorded")
    ap.add_argument("--duration", type=float, default=20.0, help="s of walking fitted")
    args = ap.parse_args()
    print(describe())
    print(f"load average before: {os.getloadavg()[0]:.2f} (1 min) on {os.cpu_count()} cores")
    factors, ramp = PERTURBATIONS["kd_x2"]
    truth = perturbed("trial_L4", factors, ramp)
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "kd_x2"
        write_trial(bag, truth, walk=args.walk)
        steps = load_steps(bag, DataSettings(duration=args.duration))
        span = steps.segments[-1].t1 - steps.segments[0].t0
        problem = ShootingProblem(steps, ParameterMap(load_params("trial_L4"), DEFAULT_FREE))
        x0 = problem.initial_vector()
        t = time.perf_counter()
        problem.residual(x0 + 1e-12)
        one_residual = time.perf_counter() - t
        t = time.perf_counter()
        problem.jacobian(x0)
        one_jacobian = time.perf_counter() - t
        problem.evaluations = 0
        outcome = run_fit(problem, x0, FitSettings())
    plain = {}
    for rtol in (1e-6, 1e-8):
        t = time.perf_counter()
        simulate(truth, duration=span, sample_rate=1000.0, rtol=rtol)
        plain[rtol] = time.perf_counter() - t
    n_seg = problem.n_seg
    print(
        f"trial: {span:.2f} s fitted, {n_seg} steps, {problem.n_residuals} residuals, {problem.n_vars} variables "
        f"({problem.n_free} parameters + {problem.n_vars - problem.n_free} segment states)"
    )
    print(
        f"fit: {outcome.wall_s:.1f} s wall ({', '.join(f'{k} {v:.1f} s' for k, v in outcome.stage_wall_s.items())}); "
        f"converged {outcome.converged} ({outcome.message})"
    )
    print(
        f"evaluations: {outcome.nfev} residuals, {outcome.njev} Jacobians, {outcome.segment_simulations} segment "
        f"simulations = {outcome.segment_simulations / n_seg:.0f} whole-trial simulations"
    )
    print(
        f"one residual evaluation (the whole trial, every segment): {one_residual:.3f} s; one Jacobian: "
        f"{one_jacobian:.2f} s; per whole-trial simulation within the fit: "
        f"{outcome.wall_s / (outcome.segment_simulations / n_seg):.3f} s"
    )
    print(
        f"plain simulation of the same {span:.1f} s at 1 kHz: {plain[1e-6]:.3f} s (rtol 1e-6), {plain[1e-8]:.3f} s "
        f"(rtol 1e-8, the fit's)"
    )
    print(f"load average after: {os.getloadavg()[0]:.2f} (1 min)")
    print(
        f"fit_wall_s={outcome.wall_s:.1f} goal_s=120 nfev={outcome.nfev} njev={outcome.njev} "
        f"trial_simulations={outcome.segment_simulations / n_seg:.0f} plain_simulation_s={plain[1e-8]:.3f}"
    )


if __name__ == "__main__":
    main()
