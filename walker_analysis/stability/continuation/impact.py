"""Natural continuation of the impact model's gait in one parameter (thesis 5.2 for the model of 2.4): the
fixed point of :mod:`walker_analysis.stability.cycle.impact_cycle` followed step by step, with its multipliers."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from walker_sim.params import ParameterError, WalkerParams

from ..cycle.impact_cycle import ImpactCycleOutcome, ImpactCycleSettings, find_impact_cycle
from .follow import ContinuationPoint, ContinuationResult, parameter_field


def _crossing(mu: complex) -> str:
    """How the largest multiplier left the unit circle."""
    if abs(mu.imag) > 1e-9:
        how = "a complex pair (Neimark-Sacker)"
    else:
        how = "through -1 (period doubling)" if mu.real < 0 else "through +1 (fold)"
    return f"multiplier {mu.real:.4f}{mu.imag:+.4f}i, {how}"


def _point(value: float, outcome: ImpactCycleOutcome) -> ContinuationPoint:
    c = outcome.cycle
    if c is None:
        return ContinuationPoint(value, outcome.status, outcome.message)
    return ContinuationPoint(
        value,
        outcome.status,
        outcome.message,
        c.period,
        c.step_length,
        c.hip_velocity,
        c.max_multiplier,
        complex(c.multipliers[0]),
        c.exponents.tolist(),
        c.fixed_point.tolist(),
    )


def continue_impact_cycle(
    params: WalkerParams,
    parameter: str,
    stop: float,
    state: np.ndarray,
    *,
    step: float,
    min_step: float | None = None,
    settings: ImpactCycleSettings = ImpactCycleSettings(),
    on_section: bool = False,
    stop_when_lost: bool = True,
    progress: Callable[[ContinuationPoint], None] | None = None,
) -> ContinuationResult:
    """Follow the impact model's gait while ``parameter`` moves from its value in ``params`` to ``stop`` (SI).

    Natural continuation: each cycle from a secant prediction of the last two; a failed point is retried with
    half the step down to ``min_step`` (default step / 16). Stops at the first unstable cycle (unless
    ``stop_when_lost`` is false), where the gait is lost, or where the parameter leaves its valid range; the
    summary then names the last good cycle and why it stopped.
    """
    name = parameter_field(parameter)
    if not (step > 0 and math.isfinite(step)):
        raise ValueError(f"step must be a positive number, got {step}")
    start = float(getattr(params, name))
    direction = 1.0 if stop >= start else -1.0
    min_step = step / 16.0 if min_step is None else float(min_step)
    points: list[ContinuationPoint] = []
    history: list[tuple[float, np.ndarray]] = []
    value, h = start, step
    stability_lost = gait_lost = None
    why = "reached the end of the sweep"
    while True:
        try:
            p = params.replace(**{name: value})
        except ParameterError as exc:
            if history and h > min_step * (1 + 1e-9):  # approach the edge of the range
                value -= direction * h
                h *= 0.5
                value += direction * h
                continue
            points.append(ContinuationPoint(value, "invalid", str(exc)))
            gait_lost = value
            why = f"{parameter} = {value:g} is out of range: {exc}"
            break
        if not history:
            outcome = find_impact_cycle(p, state, settings, on_section=on_section)
        else:
            guess = history[-1][1]
            if len(history) >= 2:
                (v0, u0), (v1, u1) = history[-2], history[-1]
                guess = u1 + (u1 - u0) * (value - v1) / (v1 - v0)
            outcome = find_impact_cycle(p, guess, settings, on_section=True)
            if not outcome.found and len(history) >= 2:
                outcome = find_impact_cycle(p, history[-1][1], settings, on_section=True)
        point = _point(value, outcome)
        if not point.found and history and h > min_step * (1 + 1e-9):
            value -= direction * h
            h *= 0.5
            value += direction * h
            continue
        points.append(point)
        if progress is not None:
            progress(point)
        if not point.found:
            gait_lost = value
            why = f"no gait at {parameter} = {value:g}: {point.message}"
            break
        history.append((value, np.array(point.fixed_point)))
        if not point.stable and stability_lost is None:
            stability_lost = value
            if stop_when_lost:
                why = f"stability lost at {parameter} = {value:g} ({_crossing(point.critical_multiplier)})"
                break
        h = min(step, 2.0 * h)
        if direction * (stop - value) <= 1e-12 * max(1.0, abs(stop)):
            break
        value = value + direction * h
        if direction * (value - stop) > 0:
            value = stop
    good = [pt for pt in points if pt.found]
    parts = [
        f"impact model ({settings.variant} map): {parameter} from {start:g} towards {stop:g}: {len(points)} points"
    ]
    stable = [pt.value for pt in good if pt.stable]
    if stable:
        parts.append(f"stable gait for {parameter} in [{min(stable):g}, {max(stable):g}]")
    if good:
        last = good[-1]
        parts.append(
            f"last cycle found at {parameter} = {last.value:g} ({'stable' if last.stable else 'unstable'}, "
            f"T = {last.period:.5f} s, max |mu| = {last.max_multiplier:.4f})"
        )
    if stability_lost is not None and not stop_when_lost:
        lost = next(pt for pt in points if pt.value == stability_lost)
        parts.append(f"stability lost at {parameter} = {stability_lost:g} ({_crossing(lost.critical_multiplier)})")
    parts.append(f"stopped: {why}")
    result = ContinuationResult(parameter, points, stability_lost, gait_lost, "; ".join(parts))
    if hasattr(result, "stop_reason"):  # the field the proposed model's continuation reports it in
        result.stop_reason = why
    return result
