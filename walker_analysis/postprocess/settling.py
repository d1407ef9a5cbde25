"""Steps of a run and the settling rule (thesis 3.6: "At least two steps were removed from the beginning and
end of each run down the ramp. If the step length and step period had not settled after two steps, more steps
were removed.").

Settling rule used here (the thesis gives no number):

1. the steps of a run are those whose both heel strikes lie inside the run's section;
2. ``min_drop`` (2) steps are dropped at each end;
3. then, at the start, the first remaining step is dropped while its period *or* length differs by more than
   ``tolerance`` (1 %) from the step before it (the gait is still changing from step to step); at the end,
   the last remaining step is dropped while it differs by more than ``tolerance`` from the step after it.

A step changes by r = |x_k / x_(k-1) - 1|. Started from (5.1) the simulated L#4 walker's steps 2 -> 3 change the
period by 5 %, 3 -> 4 by 0.3 %: the rule keeps step 4 on. The measurement noise (period 0.06 %, length 0.13 %)
is far below 1 %.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from walker_sim.gait import StepRecord

from .sections import Section


@dataclass(frozen=True)
class SettlingRule:
    min_drop: int = 2  # steps always dropped at each end of a run
    tolerance: float = 0.01  # largest relative step-to-step change of period and length of a settled step


@dataclass
class Run:
    number: int  # 1-based, in time order among the usable sections
    section: Section
    steps: list[StepRecord]  # every step inside the section
    first_used: int = 0  # steps[first_used:last_used] are used
    last_used: int = 0
    rule: str = ""  # "settling rule" or "selection file: drop a, b"
    reason: str = ""  # why no step is used ("" when some are)
    notes: list[str] = field(default_factory=list)

    @property
    def used(self) -> list[StepRecord]:
        return self.steps[self.first_used : self.last_used]

    @property
    def usable(self) -> bool:
        return bool(self.used)


def steps_in_section(steps: list[StepRecord], section: Section) -> list[StepRecord]:
    """Steps whose start (previous heel strike) and end (heel strike) lie in the section."""
    return [
        s for s in steps if section.start <= s.heel_strike_time - s.step_period and s.heel_strike_time <= section.end
    ]


def relative_changes(steps: list[StepRecord]) -> np.ndarray:
    """Per step k >= 1: max(|T_k / T_(k-1) - 1|, |L_k / L_(k-1) - 1|) of period and length; entry 0 is inf."""
    if not steps:
        return np.zeros(0)
    v = np.array([[s.step_period, s.step_length] for s in steps], dtype=np.float64)
    out = np.full(len(steps), np.inf)
    if len(steps) > 1:
        out[1:] = np.max(np.abs(v[1:] / v[:-1] - 1.0), axis=1)
    return out


def settle(run: Run, rule: SettlingRule | None = None) -> Run:
    """Apply the settling rule (module docstring) to ``run`` in place; returns it."""
    rule = rule or SettlingRule()
    n = len(run.steps)
    change = relative_changes(run.steps)
    first, last = rule.min_drop, n - rule.min_drop
    while first < last and change[first] > rule.tolerance:
        first += 1
    # the last kept step k = last - 1 is settled when its change to the step after it, change[last], is small
    while last - 1 > first and last < n and change[last] > rule.tolerance:
        last -= 1
    run.first_used, run.last_used = first, max(first, last)
    run.rule = (
        f"settling rule: >= {rule.min_drop} steps dropped at each end, then until the step-to-step "
        f"change of period and length is <= {100 * rule.tolerance:g} %"
    )
    if not run.used:
        run.reason = f"no settled step left: {n} steps in the run, {rule.min_drop} dropped at each end" + (
            ", the rest had not settled" if n > 2 * rule.min_drop else ""
        )
    return run


def trim(run: Run, drop_start: int, drop_end: int) -> Run:
    """A fixed selection instead of the settling rule (from a selection file); still >= 0 steps each end."""
    n = len(run.steps)
    run.first_used, run.last_used = min(drop_start, n), max(min(drop_start, n), n - drop_end)
    run.rule = f"selection file: {drop_start} steps dropped at the start, {drop_end} at the end"
    if not run.used:
        run.reason = f"no step left: {n} steps in the run, {drop_start} + {drop_end} dropped by the selection file"
    return run
