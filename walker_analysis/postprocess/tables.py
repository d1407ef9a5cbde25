"""Per-step and per-trial tables of a post-processed trial (thesis 3.6 step 9, 5.4).

Per-trial statistics of each measure x (step period s, step length m, hip velocity m/s), as 5.4 defines them:

* mean        = mean of x over all used steps of all runs of the trial;
* Steps Stdv  = standard deviation of x over all used steps of all runs;
* Trial Stdv  = standard deviation of the per-run averages of x (one average per run down the ramp).

Sample standard deviations (N - 1, as Matlab's ``std``, which the thesis's program used); NaN for fewer than
two values.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .process import TrialResult

MEASURES = ("step_period", "step_length", "hip_velocity")
UNITS = {"step_period": "s", "step_length": "m", "hip_velocity": "m/s"}
STEP_COLUMNS = (
    "trial",
    "run",
    "step",
    "used",
    "heel_strike_time_s",
    "stance_leg",
    "step_period_s",
    "step_length_m",
    "hip_velocity_mps",
    "lead_angle_rad",
    "trail_angle_rad",
)


def _std(values: Sequence[float]) -> float:
    return float(np.std(values, ddof=1)) if len(values) > 1 else math.nan


def trial_summary(result: TrialResult) -> dict[str, Any]:
    """Mean, Steps Stdv and Trial Stdv of each measure, plus the trial's b/l, r_g/l and counts."""
    p = result.trial.params
    runs = result.used_runs
    row: dict[str, Any] = {
        "trial": result.name,
        "bag": str(result.trial.path),
        "b_over_l": p.com_distance / p.leg_length,
        "rg_over_l": p.radius_of_gyration / p.leg_length,
        "runs": len(runs),
        "steps": sum(len(r.used) for r in runs),
        "runs_rejected": sum(1 for r in result.runs if not r.usable),
        "sections_rejected": sum(1 for s in result.sections if not s.usable),
    }
    for m in MEASURES:
        values = [getattr(s, m) for r in runs for s in r.used]
        per_run = [float(np.mean([getattr(s, m) for s in r.used])) for r in runs]
        row[m] = float(np.mean(values)) if values else math.nan
        row[m + "_steps_std"] = _std(values)
        row[m + "_trial_std"] = _std(per_run)
    return row


def step_rows(result: TrialResult) -> list[dict[str, Any]]:
    rows = []
    for run in result.runs:
        for k, s in enumerate(run.steps):
            rows.append(
                {
                    "trial": result.name,
                    "run": run.number,
                    "step": k + 1,
                    "used": int(run.first_used <= k < run.last_used),
                    "heel_strike_time_s": s.heel_strike_time,
                    "stance_leg": s.stance_leg,
                    "step_period_s": s.step_period,
                    "step_length_m": s.step_length,
                    "hip_velocity_mps": s.hip_velocity,
                    "lead_angle_rad": s.lead_angle,
                    "trail_angle_rad": s.trail_angle,
                }
            )
    return rows


def section_rows(result: TrialResult) -> list[dict[str, Any]]:
    """Every section: the runs (with their steps and means) and the rejected parts with the reason."""
    rows = []
    runs = {id(r.section): r for r in result.runs}
    for s in sorted(
        result.sections + [r.section for r in result.runs if id(r.section) not in {id(x) for x in result.sections}],
        key=lambda x: x.start,
    ):
        run = runs.get(id(s))
        row: dict[str, Any] = {
            "trial": result.name,
            "start_s": s.start,
            "end_s": s.end,
            "peaks": s.peaks,
            "run": run.number if run else "",
            "status": "",
            "steps": "",
            "used_steps": "",
            "dropped_start": "",
            "dropped_end": "",
            "rule": "",
            "reason": s.reason,
        }
        if run is None:
            row["status"] = "replaced by the selection file" if s.usable else "rejected"
        else:
            row.update(
                status="used" if run.usable else "rejected",
                steps=len(run.steps),
                used_steps=len(run.used),
                dropped_start=run.first_used,
                dropped_end=len(run.steps) - run.last_used,
                rule=run.rule,
                reason=run.reason,
            )
            for m in MEASURES:
                row[m] = float(np.mean([getattr(x, m) for x in run.used])) if run.usable else ""
        rows.append(row)
    return rows


def write_csv(path: Path, rows: Iterable[dict[str, Any]], columns: Sequence[str] | None = None) -> Path:
    rows = list(rows)
    if columns is None:
        columns = []
        for r in rows:
            columns += [k for k in r if k not in columns]
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=list(columns), extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: _fmt(v) for k, v in r.items()})
    return path


def _fmt(v: Any) -> Any:
    if isinstance(v, (float, np.floating)):
        return "" if math.isnan(v) else repr(float(v))
    if isinstance(v, np.integer):
        return int(v)
    return v


def write_trial_tables(result: TrialResult, out: Path) -> dict[str, Path]:
    """steps.csv, sections.csv, kinematics.csv, summary.csv/json in ``out`` (created)."""
    out.mkdir(parents=True, exist_ok=True)
    k = result.kinematics
    files = {
        "steps": write_csv(out / "steps.csv", step_rows(result), STEP_COLUMNS),
        "sections": write_csv(out / "sections.csv", section_rows(result)),
    }
    kin = out / "kinematics.csv"
    header = "run,t_s,alpha_rad,alpha_dot_radps,alpha_ddot_radps2"
    np.savetxt(
        kin,
        np.column_stack((k.run, k.t, k.alpha, k.alpha_dot, k.alpha_ddot)),
        delimiter=",",
        header=header,
        comments="",
        fmt=["%d", "%.6f", "%.7g", "%.7g", "%.7g"],
    )
    files["kinematics"] = kin
    summary = trial_summary(result)
    files["summary"] = write_csv(out / "summary.csv", [summary])
    meta = {
        "summary": summary,
        "notes": result.notes,
        "warnings": result.trial.warnings,
        "calibration": None
        if result.trial.calibration is None
        else {
            "inclinometer_offset_rad": result.trial.calibration.offset,
            "standing_window_s": list(result.trial.calibration.window),
        },
        "problem": result.problem(),
    }
    (out / "summary.json").write_text(json.dumps(_clean(meta), indent=2, default=str), encoding="utf-8")
    files["summary_json"] = out / "summary.json"
    return files


def _clean(v: Any) -> Any:
    """NaN/inf -> None, recursively (strict JSON)."""
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v
