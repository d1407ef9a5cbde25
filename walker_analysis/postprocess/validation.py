"""Validation of the models against post-processed trials (thesis 5.4): figures 5.4, 5.5, 3.5 and the table of
relative errors, each with its data as CSV.

Model gait of a trial (its walker_params from the metadata; only b and r_g differ between L#1-L#6, Table 5.3):

* a bundled validation set (trial_L1 ... trial_L6, same numbers): the gait of ``walker trials``
  (:func:`walker_sim.continuation.trial_gaits`: continuation from L#4 as the thesis did, mean and std of the last 10
  steps);
* any other parameters: a direct simulation from the thesis initial condition (5.1)/(5.2); when the walker
  falls, continuation from L#4 (:func:`walker_sim.continuation.continue_gait`, 8 stages); summarised by the
  same :func:`walker_sim.gait.gait_summary`.

Where the impact model does not settle (thesis: L#6) the figure shows its mean +- step std, as the thesis did.
The impact map is ``impact_variant`` (default ``thesis``: point-mass legs in the impact, with which (5.2) is on
the gait; the fig5_4.csv column ``impact_variant`` records it).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from walker_sim.continuation import continue_gait, trial_gaits
from walker_sim.gait import gait_summary
from walker_sim.params import WalkerParams, load_params
from walker_sim.simulation import Simulator, simulate

from .batch import BatchResult, process_batch
from .process import TrialResult
from .selection import TrialSelection
from .settling import SettlingRule
from .tables import MEASURES, trial_summary, write_csv

MODELS = (("proposed", "hunt_crossley"), ("impact", "impact"))
SETTLE_STEPS = 20


@functools.lru_cache(maxsize=4)
def _bundled_trial_gaits(model: str, impact_variant: str) -> dict[str, dict]:
    return trial_gaits(model, impact_variant)


def bundled_trial_label(params: WalkerParams) -> str | None:
    """ "L4" when ``params`` are the bundled trial_L4 set (same model numbers), else None."""
    for k in range(1, 7):
        q = load_params(f"trial_L{k}")
        if np.allclose(q.as_array(), params.as_array(), rtol=1e-12, atol=0.0):
            return f"L{k}"
    return None


def model_gait(params: WalkerParams, model: str, impact_variant: str = "thesis") -> dict[str, Any]:
    """Settled gait of ``model`` at ``params``: b_over_l, fell, steps, step_period/_std, step_length/_std,
    hip_velocity/_std (s, m, m/s; mean and std of the last 10 steps), how it was reached."""
    label = bundled_trial_label(params)
    if label is not None:
        row = dict(_bundled_trial_gaits(model, impact_variant)[label])
        row["source"] = f"walker trials ({label}, continuation from L#4)" if label != "L4" else "walker trials (L4)"
        return row
    direct = simulate(params, model, SETTLE_STEPS * 0.6, impact_variant=impact_variant)
    if direct.fell is None:
        row = gait_summary(params, direct.steps, None)
        row["source"] = "direct simulation from (5.1)/(5.2)"
        return row
    result = continue_gait(
        load_params("trial_L4"), params, model, stages=8, steps_per_stage=SETTLE_STEPS, impact_variant=impact_variant
    )
    row = gait_summary(params, result.simulator.steps if result.simulator else [], result.fell)
    row["source"] = "continuation from L#4 (a direct start fell)"
    return row


def model_kinematics(params: WalkerParams, steps: int = 4, sample_rate: float = 1000.0) -> dict[str, np.ndarray]:
    """alpha, alpha_dot (exact, from the state) and alpha_ddot (its central difference) of the proposed model on
    its settled gait, over ``steps`` steps from a heel strike of leg 1; t from that strike (s, rad, rad/s, rad/s^2)."""
    duration = 14.0
    direct = simulate(params, "hunt_crossley", duration, sample_rate=sample_rate)
    if direct.fell is None:
        samples, strikes = direct.samples, direct.heel_strikes
    else:
        cont = continue_gait(load_params("trial_L4"), params, "hunt_crossley", stages=8, steps_per_stage=SETTLE_STEPS)
        if cont.fell is not None:
            raise RuntimeError(f"the proposed model does not walk at {params.name}: {cont.fell}")
        sim = Simulator(params, "hunt_crossley", cont.state, initial_support=cont.support)
        adv = sim.advance(8.0, np.arange(0.0, 8.0, 1.0 / sample_rate))
        samples, strikes = adv.samples, sim.heel_strikes
    assert samples is not None  # simulate() with a sample_rate
    leg1 = [s.time for s in strikes if s.leg == 0]
    t_end = float(samples[-1, 0])
    period = float(np.median(np.diff([s.time for s in strikes]))) if len(strikes) > 2 else 0.5
    candidates = [t for t in leg1 if t + steps * period < t_end - 0.1]
    if not candidates:
        raise RuntimeError(f"the proposed model at {params.name} gives no {steps} steps from a strike of leg 1")
    start = candidates[-1]
    sel = (samples[:, 0] >= start) & (samples[:, 0] <= start + steps * period)
    t = samples[sel, 0]
    alpha = samples[sel, 3] - samples[sel, 4]
    alpha_dot = samples[sel, 7] - samples[sel, 8]
    return {"t": t - start, "alpha": alpha, "alpha_dot": alpha_dot, "alpha_ddot": np.gradient(alpha_dot, t)}


def experiment_kinematics(result: TrialResult, steps: int = 4) -> dict[str, np.ndarray]:
    """The Fourier-fit kinematics over up to ``steps`` used steps of the longest run, from a strike of leg 1."""
    run = max(result.used_runs, key=lambda r: len(r.used))
    used = run.used
    k0 = next((k for k, s in enumerate(used[:-1]) if s.stance_leg == 1), 0)
    n = max(1, min(steps, len(used) - 1 - k0))
    t0 = used[k0].heel_strike_time
    t1 = used[k0 + n].heel_strike_time if k0 + n < len(used) else t0 + used[k0].step_period
    kin = result.kinematics
    sel = (kin.run == run.number) & (kin.t >= t0) & (kin.t <= t1)
    return {
        "t": kin.t[sel] - t0,
        "alpha": kin.alpha[sel],
        "alpha_dot": kin.alpha_dot[sel],
        "alpha_ddot": kin.alpha_ddot[sel],
        "steps": n,
        "run": run.number,
        "t0": t0,
    }


def relative_error_rows(results: Sequence[TrialResult], gaits: Mapping[str, Mapping[str, dict]]) -> list[dict]:
    """Per trial and measure: experiment mean, each model's value, (model - experiment) / experiment."""
    rows = []
    for r in results:
        s = trial_summary(r)
        for m in MEASURES:
            row: dict[str, Any] = {
                "trial": r.name,
                "b_over_l": s["b_over_l"],
                "measure": m,
                "experiment": s[m],
                "steps_std": s[m + "_steps_std"],
                "trial_std": s[m + "_trial_std"],
            }
            for name, _ in MODELS:
                g = gaits[r.name][name]
                row[name] = g[m]
                row[f"{name}_relative_error"] = (g[m] - s[m]) / s[m] if s[m] else math.nan
            rows.append(row)
    return rows


@dataclass
class ValidationReport:
    batch: BatchResult
    gaits: dict[str, dict[str, dict]] = field(default_factory=dict)  # trial -> model -> gait row
    files: dict[str, Path] = field(default_factory=dict)
    kinematics_trial: str = ""


def run_validation(
    bags: Sequence[Path | str],
    out: Path,
    selections: Mapping[str, TrialSelection] | None = None,
    *,
    impact_variant: str = "thesis",
    kinematics_trial: str | None = None,
    rule: SettlingRule | None = None,
    progress: Callable[[str], None] | None = None,
) -> ValidationReport:
    """Process the trials, simulate both models at each trial's parameters, write figures 5.4/5.5/3.5 (PNG,
    PDF, CSV) and relative_errors.csv into ``out``."""
    from ..gait import EV_PEAK, EV_PEAK_TIME, acceleration_magnitude
    from .figures import figure_3_5, figure_5_4, figure_5_5

    out = Path(out)
    batch = process_batch(bags, out, selections, rule=rule, progress=progress)
    report = ValidationReport(batch)
    results = sorted(batch.results, key=lambda r: r.trial.params.com_distance / r.trial.params.leg_length)
    if not results:
        return report
    for r in results:
        if progress:
            progress(
                f"{r.name}: simulating both models at b/l = "
                f"{r.trial.params.com_distance / r.trial.params.leg_length:.4f}"
            )
        report.gaits[r.name] = {name: model_gait(r.trial.params, model, impact_variant) for name, model in MODELS}
    # figure 5.4 + its data
    rows54 = []
    for r in results:
        s = trial_summary(r)
        row = {"trial": r.name, "b_over_l": s["b_over_l"], "runs": s["runs"], "steps": s["steps"]}
        for m in MEASURES:
            row.update(
                {
                    f"experiment_{m}": s[m],
                    f"experiment_{m}_steps_std": s[m + "_steps_std"],
                    f"experiment_{m}_trial_std": s[m + "_trial_std"],
                }
            )
        for name, _ in MODELS:
            g = report.gaits[r.name][name]
            for m in MEASURES:
                row[f"{name}_{m}"] = g[m]
                row[f"{name}_{m}_std"] = g[m + "_std"]
            row[f"{name}_status"] = g["fell"] or "walking"
            row[f"{name}_source"] = g.get("source", "")
        row["impact_variant"] = impact_variant  # which impact map (docs/physics.md)
        rows54.append(row)
    report.files["fig5_4_csv"] = write_csv(out / "fig5_4.csv", rows54)
    x = np.array([r["b_over_l"] for r in rows54])
    exp = {
        k[len("experiment_") :]: np.array([r[k] for r in rows54], dtype=float)
        for k in rows54[0]
        if k.startswith("experiment_")
    }
    models = {
        name: {
            k[len(name) + 1 :]: np.array([r[k] for r in rows54], dtype=float)
            for k in rows54[0]
            if k.startswith(name + "_") and not k.endswith(("_status", "_source", "_variant"))
        }
        for name, _ in MODELS
    }
    report.files["fig5_4"] = figure_5_4(x, exp, models, out / "fig5_4.png")
    report.files["relative_errors"] = write_csv(out / "relative_errors.csv", relative_error_rows(results, report.gaits))
    # figure 5.5 and 3.5 for one trial (L#4 as in the thesis, when present)
    names = {r.name: r for r in results}
    chosen = names.get(kinematics_trial or "L#4")
    if chosen is None:
        chosen = results[len(results) // 2]
        if kinematics_trial and progress:
            progress(f"no usable trial {kinematics_trial!r} for figures 5.5/3.5; using {chosen.name}")
    report.kinematics_trial = chosen.name
    if progress:
        progress(f"{chosen.name}: kinematics of the proposed model for figure 5.5")
    ek = experiment_kinematics(chosen)
    mk = model_kinematics(chosen.trial.params, steps=int(ek["steps"]))
    report.files["fig5_5"] = figure_5_5(ek, mk, chosen.name, out / "fig5_5.png")
    rows55 = [
        {"source": "experiment", "t_s": t, "alpha_rad": a, "alpha_dot_radps": ad, "alpha_ddot_radps2": add}
        for t, a, ad, add in zip(ek["t"], ek["alpha"], ek["alpha_dot"], ek["alpha_ddot"])
    ]
    rows55 += [
        {"source": "proposed model", "t_s": t, "alpha_rad": a, "alpha_dot_radps": ad, "alpha_ddot_radps2": add}
        for t, a, ad, add in zip(mk["t"], mk["alpha"], mk["alpha_dot"], mk["alpha_ddot"])
    ]
    report.files["fig5_5_csv"] = write_csv(out / "fig5_5.csv", rows55)
    trial = chosen.trial
    run = max(chosen.used_runs, key=lambda r: len(r.used))
    t0 = run.used[0].heel_strike_time - run.used[0].step_period
    t1 = min(run.section.end, t0 + 3.0)
    es = (trial.encoder_times >= t0) & (trial.encoder_times <= t1)
    acs = (trial.accel_times >= t0) & (trial.accel_times <= t1)
    strikes = chosen.analysis.strikes
    ss = (strikes[:, EV_PEAK_TIME] >= t0) & (strikes[:, EV_PEAK_TIME] <= t1) if strikes.size else np.zeros(0, bool)
    mag = acceleration_magnitude(trial.accel_xyz[acs])
    report.files["fig3_5"] = figure_3_5(
        trial.encoder_times[es],
        trial.alpha[es],
        trial.accel_times[acs],
        mag,
        strikes[ss, EV_PEAK_TIME],
        strikes[ss, EV_PEAK],
        chosen.name,
        out / "fig3_5.png",
    )
    write_csv(
        out / "fig3_5_alpha.csv", ({"t_s": t, "alpha_rad": a} for t, a in zip(trial.encoder_times[es], trial.alpha[es]))
    )
    write_csv(
        out / "fig3_5_acceleration.csv",
        ({"t_s": t, "accel_magnitude_mps2": a} for t, a in zip(trial.accel_times[acs], mag)),
    )
    write_csv(
        out / "fig3_5_heel_strikes.csv",
        ({"touchdown_t_s": row[0], "peak_t_s": row[EV_PEAK_TIME], "peak_mps2": row[EV_PEAK]} for row in strikes[ss]),
        ("touchdown_t_s", "peak_t_s", "peak_mps2"),
    )
    return report
