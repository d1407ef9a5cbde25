"""The measured-stability study: one runner evaluation per trial (a given bag, or a simulated disturbed trial
written to a bag first), the three data-driven measures and their agreement with the model-based values."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from walker_sim.sensors import SensorConfig

from .floquet import model_floquet_multipliers
from .return_map import midswing_sections, return_map_multiplier
from .rosenstein import rosenstein_lyapunov
from .synthesis import simulate_disturbed_trial, write_disturbed_trial_bag
from .trial import MeasuredTrial, MeasuredTrialError, load_measured_trial
from .variability import step_variability

ROSENSTEIN_SAMPLE_PERIOD_S = 0.004  # alpha decimated to ~250 Hz: ~120 samples a step is plenty


def analyse_trial(trial: MeasuredTrial) -> dict[str, Any]:
    """The three data-driven measures of a trial: variability, return-map multiplier, Rosenstein exponent."""
    variability = step_variability(trial.steps)
    period = variability["step_period_mean_s"]
    sections = midswing_sections(trial.encoder_times, trial.alpha, trial.incl_times, trial.inclination)
    return_map = return_map_multiplier(sections)
    dec = max(1, int(round(ROSENSTEIN_SAMPLE_PERIOD_S / trial.sample_period)))
    ros = rosenstein_lyapunov(trial.alpha[::dec], trial.sample_period * dec, period)
    return {
        "variability": variability,
        "return_map": return_map,
        "sections": int(sections.times.size),
        "rosenstein": ros,
        "section_states": sections.states.tolist(),
        "section_direction": sections.direction.tolist(),
    }


def evaluate_measured(payload: dict) -> dict:
    """Runner evaluation of one trial.

    payload ``{"bag": path}``: a recorded trial (the model references are added when its metadata has the walker
    and ``"model_reference": true``). payload ``{"params": name, "bag": path, "steps", "kick_std", "seed",
    "sample_rate"}``: simulate a disturbed trial of that walker, write it to ``bag`` (sensor noise seeded by
    ``seed``), then analyse the bag; the model-based values are computed on the same walker and compared.
    """
    import shutil
    import time as _time

    start = _time.perf_counter()
    bag = Path(payload["bag"])
    model: dict[str, Any] = {}
    try:
        if "params" in payload:
            from ..seed import seed_from_params, settle

            seed = settle(seed_from_params(payload["params"]), steps=int(payload.get("settle_steps", 40)))
            rate = float(payload.get("sample_rate", 1000.0))
            trial = simulate_disturbed_trial(
                seed.params,
                seed.state,
                seed.support,
                int(payload.get("steps", 300)),
                float(payload.get("kick_std", 0.01)),
                rate,
                seed=int(payload.get("seed", 0)),
                wall_time_limit=float(payload.get("wall_time_limit", 300.0)),
            )
            if trial.fell is not None:
                return {"outcome": "fell", "step": len(trial.steps), "error": trial.fell}
            if bag.exists():
                shutil.rmtree(bag) if bag.is_dir() else bag.unlink()
            write_disturbed_trial_bag(
                bag,
                trial,
                seed.params,
                rate,
                SensorConfig(seed=int(payload.get("seed", 0))),
                label=f"disturbed seed {payload.get('seed', 0)}",
                simulation={"kick_std": payload.get("kick_std", 0.01), "seed": payload.get("seed", 0)},
            )
            exact_alpha = trial.rows[:, 3] - trial.rows[:, 4]
            period = float(np.mean([s.step_period for s in trial.steps]))
            dec = max(1, int(round(ROSENSTEIN_SAMPLE_PERIOD_S * rate)))
            model["rosenstein_exact_alpha_per_s"] = rosenstein_lyapunov(exact_alpha[::dec], dec / rate, period)[
                "lyapunov_per_s"
            ]
            model["step_period_cv_truth"] = float(np.std([s.step_period for s in trial.steps], ddof=1) / period)
            assert seed.support is not None  # settled on the proposed model (seed_from_params' default)
            multipliers = model_floquet_multipliers(seed.params, seed.state, seed.support)
            model["floquet_multipliers_abs"] = np.abs(multipliers).tolist()
            model["max_floquet_multiplier"] = float(np.abs(multipliers[0]))
        measured = load_measured_trial(bag)
        result = analyse_trial(measured)
        if "params" not in payload and payload.get("model_reference"):
            from ..seed import SeedError, seed_from_bag, settle

            seed = settle(seed_from_bag(bag), steps=40)
            if seed.support is None:
                raise SeedError(f"{bag}: the model reference needs the proposed model, the bag's is {seed.model}")
            multipliers = model_floquet_multipliers(seed.params, seed.state, seed.support)
            model["floquet_multipliers_abs"] = np.abs(multipliers).tolist()
            model["max_floquet_multiplier"] = float(np.abs(multipliers[0]))
    except MeasuredTrialError as exc:
        return {"outcome": "too_few_steps", "error": str(exc)}
    except Exception as exc:  # noqa: BLE001 - a bad bag or seed is this trial's result
        from ...postprocess.trial import TrialError
        from ..seed import SeedError

        if isinstance(exc, (TrialError, SeedError, FileNotFoundError)):
            return {"outcome": "bad_input", "error": f"{type(exc).__name__}: {exc}"}
        raise
    result.update(
        {
            "outcome": "ok",
            "trial": measured.name,
            "bag": str(bag),
            "warnings": measured.warnings,
            "model": model,
            "wall_s": _time.perf_counter() - start,
        }
    )
    if model.get("max_floquet_multiplier") is not None:
        result["agreement"] = agreement(
            result,
            model,
            int(
                result["return_map"]["parities"].get("leg1_stance", result["return_map"]["parities"].get("leg1_swing"))[
                    "stride_pairs"
                ]
            ),
        )
    return result


def multiplier_tolerance(stride_pairs: int, multiplier: float) -> float:
    """Tolerance on the measured max multiplier: 3 standard errors of the stride-map estimate, >= 0.15.

    The kicks make the stride map's regression noise ~ its signal (residual std ~ 1 in standardised units),
    so an eigenvalue of B has a standard error ~ 1/sqrt(n) for n pairs of one parity; lambda = sqrt(mu)
    carries it as d lambda = d mu / (2 lambda); two parities are averaged (/ sqrt 2): 0.20 at 300 steps
    for lambda = 0.45. The floor covers the estimator's systematic error: three measured coordinates for three
    slow modes of similar modulus (0.45, 0.43) and attenuation by the inclinometer's errors; measured over
    6 seeds: mean 0.451 (150 steps), 0.461 (300), 0.381 (600) for a model value of 0.451
    (docs/stability_studies.md).
    """
    return max(
        MULTIPLIER_TOLERANCE_FLOOR, 3.0 / math.sqrt(stride_pairs) / (2.0 * max(multiplier, 0.1)) / math.sqrt(2.0)
    )


MULTIPLIER_TOLERANCE_FLOOR = 0.15
ROSENSTEIN_RELATIVE_TOLERANCE = 0.10  # measured alpha (7200 cpr encoders) vs the model's exact alpha


def agreement(result: dict[str, Any], model: dict[str, Any], stride_pairs: int) -> dict[str, Any]:
    """Measured vs model-based values with their tolerances and pass flags."""
    lam_m, lam = result["return_map"]["max_multiplier"], model["max_floquet_multiplier"]
    tol = multiplier_tolerance(stride_pairs, lam)
    out: dict[str, Any] = {
        "multiplier_difference": lam_m - lam,
        "multiplier_tolerance": tol,
        "multiplier_ok": abs(lam_m - lam) <= tol,
    }
    if "rosenstein_exact_alpha_per_s" in model:
        ref = model["rosenstein_exact_alpha_per_s"]
        rel = result["rosenstein"]["lyapunov_per_s"] / ref - 1.0
        out.update(
            {
                "rosenstein_relative_difference": rel,
                "rosenstein_tolerance": ROSENSTEIN_RELATIVE_TOLERANCE,
                "rosenstein_ok": abs(rel) <= ROSENSTEIN_RELATIVE_TOLERANCE,
            }
        )
    if "step_period_cv_truth" in model:
        cv, ref = result["variability"]["step_period_cv"], model["step_period_cv_truth"]
        out.update(
            {
                "period_cv_relative_difference": cv / ref - 1.0,
                "period_cv_tolerance": 0.05,
                "period_cv_ok": abs(cv / ref - 1.0) <= 0.05,
            }
        )
    return out
