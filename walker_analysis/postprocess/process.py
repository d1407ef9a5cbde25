"""One trial end to end (thesis 3.6): load, calibrate, find the runs, apply the selection / settling rule,
measure the steps with the live node's code, fit alpha's derivatives."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from walker_sim.gait import StepRecord

from ..gait import DetectorConfig, OfflineAnalysis, analyze_arrays
from .fourier import fourier_derivatives
from .sections import Section, SectionCriteria, find_sections
from .selection import TrialSelection
from .settling import Run, SettlingRule, settle, steps_in_section, trim
from .trial import TrialData, TrialError, load_trial


@dataclass
class Kinematics:
    run: np.ndarray  # run number of each sample
    t: np.ndarray  # s
    alpha: np.ndarray  # rad
    alpha_dot: np.ndarray  # rad/s
    alpha_ddot: np.ndarray  # rad/s^2


@dataclass
class TrialResult:
    trial: TrialData
    sections: list[Section]
    runs: list[Run]
    analysis: OfflineAnalysis
    kinematics: Kinematics
    selection: TrialSelection  # what was used (automatic or from the file), re-usable
    notes: list[str] = field(default_factory=list)

    @property
    def name(self) -> str:
        return self.trial.name

    @property
    def used_runs(self) -> list[Run]:
        return [r for r in self.runs if r.usable]

    @property
    def usable(self) -> bool:
        return bool(self.used_runs)

    def problem(self) -> str:
        """Why the trial gives no data ('' when it does)."""
        if self.usable:
            return ""
        parts = [f"run {r.number} ({r.section.start:.1f}-{r.section.end:.1f} s): {r.reason}" for r in self.runs]
        parts += [f"{s.start:.1f}-{s.end:.1f} s: {s.reason}" for s in self.sections if not s.usable]
        return "no usable section: " + "; ".join(parts) if parts else "no usable section"


def _manual_section(t0: float, t1: float, trial: TrialData, criteria: SectionCriteria) -> Section:
    from .sections import alpha_extrema

    sel = (trial.encoder_times >= t0) & (trial.encoder_times <= t1)
    pt, pv = alpha_extrema(trial.encoder_times[sel], trial.alpha[sel], criteria.extremum_prominence)
    return Section(t0, t1, True, "", pt, pv)


def select_runs(
    trial: TrialData,
    sections: list[Section],
    steps: list[StepRecord],
    selection: TrialSelection | None,
    rule: SettlingRule,
    criteria: SectionCriteria,
) -> tuple[list[Run], TrialSelection]:
    """Runs with their used steps: automatic sections + settling rule, or as the selection file says."""
    sel = selection or TrialSelection()
    if sel.runs is not None:
        chosen = [_manual_section(a, b, trial, criteria) for a, b in sel.runs]
    else:
        chosen = [s for s in sections if s.usable]
    unknown = sorted(n for n in set(sel.exclude_runs) | set(sel.trim) if not 1 <= n <= len(chosen))
    if unknown:
        raise TrialError(
            trial.name,
            f"selection file names run(s) {', '.join(map(str, unknown))}, but the trial has {len(chosen)} run(s)",
            trial.path,
        )
    runs: list[Run] = []
    used = TrialSelection(runs=[(s.start, s.end) for s in chosen])
    for k, s in enumerate(chosen, start=1):
        run = Run(k, s, steps_in_section(steps, s))
        if k in sel.exclude_runs:
            run.reason = "excluded by the selection file"
            run.rule = "selection file"
            runs.append(run)
            used.exclude_runs.append(k)
            continue
        fixed = sel.trim_for(k)
        if fixed is not None:
            trim(run, *fixed)
        else:
            settle(run, rule)
        if run.usable:
            used.trim[k] = (run.first_used, len(run.steps) - run.last_used)
        runs.append(run)
    return runs, used


def run_kinematics(trial: TrialData, runs: list[Run]) -> Kinematics:
    """alpha, alpha_dot, alpha_ddot by the moving-window Fourier fit over the used steps of each run."""
    parts = []
    for run in runs:
        if not run.usable:
            continue
        used = run.used
        t0 = used[0].heel_strike_time - used[0].step_period
        t1 = used[-1].heel_strike_time
        period = float(np.mean([s.step_period for s in used]))
        margin = 0.1 * period  # keeps the fit's half window inside the data
        sel = (trial.encoder_times >= t0 - margin) & (trial.encoder_times <= t1 + margin)
        t, a, ad, add = fourier_derivatives(trial.encoder_times[sel], trial.alpha[sel], period)
        keep = (t >= t0) & (t <= t1)
        parts.append((np.full(int(keep.sum()), run.number), t[keep], a[keep], ad[keep], add[keep]))
    if not parts:
        z = np.zeros(0)
        return Kinematics(z.astype(int), z, z, z, z)
    return Kinematics(*(np.concatenate([p[i] for p in parts]) for i in range(5)))


def accepted_samples(trial: TrialData, analysis: OfflineAnalysis) -> TrialData:
    """The trial with only the sensor samples the gait pipeline accepted (non-finite values, stamps out of
    order or implausibly close removed), so nothing downstream sees a sample the steps were not made from."""
    enc, acc = analysis.encoder_ok, analysis.accel_ok
    if enc is None or acc is None or (enc.all() and acc.all()):
        return trial
    return dataclasses.replace(
        trial,
        encoder_times=trial.encoder_times[enc],
        encoder_positions=trial.encoder_positions[enc],
        accel_times=trial.accel_times[acc],
        accel_xyz=trial.accel_xyz[acc],
    )


def process_trial(
    trial: TrialData | Path | str,
    selection: TrialSelection | None = None,
    *,
    criteria: SectionCriteria | None = None,
    rule: SettlingRule | None = None,
    detector: DetectorConfig | None = None,
    progress: Callable[[str], None] | None = None,
) -> TrialResult:
    """Post-process one trial (TrialError when it cannot be loaded; a result with ``usable`` False when it
    has no usable run -- ``problem()`` says why)."""
    if not isinstance(trial, TrialData):
        trial = load_trial(trial, progress)
    criteria = criteria or SectionCriteria()
    rule = rule or SettlingRule()
    if progress:
        progress(f"{trial.name}: {trial.duration:.1f} s; finding runs and heel strikes")
    analysis = analyze_arrays(
        trial.encoder_times, trial.encoder_positions, trial.accel_times, trial.accel_xyz, trial.geometry, detector
    )
    notes = []
    if analysis.rejected:
        # the live node's validation (one pipeline): the sections and the alpha fits use the accepted samples only
        trial = accepted_samples(trial, analysis)
        notes.append(
            "rejected (gait pipeline): "
            + ", ".join(f"{reason} x{n}" for reason, n in sorted(analysis.rejected.items()))
        )
    sections = find_sections(trial.encoder_times, trial.alpha, criteria)
    runs, used = select_runs(trial, sections, analysis.steps, selection, rule, criteria)
    kin = run_kinematics(trial, runs)
    if trial.calibration is not None and math.isfinite(trial.calibration.window[0]):
        notes.append(
            f"inclinometer offset {math.degrees(trial.calibration.offset):+.2f} deg (standing "
            f"{trial.calibration.window[0]:.1f}-{trial.calibration.window[1]:.1f} s)"
        )
    return TrialResult(trial, sections, runs, analysis, kin, used, notes)
