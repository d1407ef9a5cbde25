"""Following the gait while one parameter moves (thesis 5.2, done there by hand), with its stability.

Natural-parameter continuation: at each parameter value the limit cycle is found by Newton shooting
(:mod:`.limit_cycle`) from a prediction extrapolated from the last two cycles (the previous cycle alone at
the start). When Newton fails the step is halved (down to ``min_step``) before the gait is declared lost.
Reported: where the gait loses stability (a nontrivial multiplier of the heel-strike map leaving the unit
circle: through -1 a period doubling, through +1 a fold) or disappears (fall, no gait).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from walker_sim.params import ARRAY_FIELDS, ParameterError, WalkerParams

from . import limit_cycle as lc

#: Short names accepted for the swept parameter (thesis symbols)
ALIASES = {"b": "com_distance", "r_g": "radius_of_gyration", "rg": "radius_of_gyration", "gamma": "ramp_angle",
           "M": "hip_mass", "m": "leg_mass", "l": "leg_length", "rho": "foot_radius", "mu_s": "static_friction",
           "mu_c": "coulomb_friction", "k_s": "contact_stiffness", "k_d": "contact_damping"}


def parameter_field(name: str) -> str:
    """The WalkerParams field of a parameter name or alias (SI units: m, kg, rad...)."""
    fieldname = ALIASES.get(name, name)
    if fieldname not in ARRAY_FIELDS:
        raise ParameterError("parameter", f"unknown parameter {name!r}: one of {', '.join(sorted(ALIASES))} "
                                          f"or a field of {', '.join(ARRAY_FIELDS)}")
    return fieldname


@dataclass
class ContinuationPoint:
    value: float                          # the swept parameter, SI
    status: str                           # CycleOutcome.status
    message: str
    period: float = math.nan             # s
    step_length: float = math.nan        # m
    hip_velocity: float = math.nan       # m/s
    max_multiplier: float = math.nan     # largest |mu| of the nontrivial Poincare multipliers
    critical_multiplier: complex = complex(math.nan, math.nan)
    exponents: list[float] = field(default_factory=list)     # 1/s
    fixed_point: list[float] = field(default_factory=list)

    @property
    def found(self) -> bool:
        return self.status == "converged"

    @property
    def stable(self) -> bool:
        return self.found and self.max_multiplier < 1.0

    def to_row(self) -> dict[str, Any]:
        return {"value": self.value, "status": self.status, "stable": self.stable, "period_s": self.period,
                "step_length_m": self.step_length, "hip_velocity_m_s": self.hip_velocity,
                "max_abs_multiplier": self.max_multiplier, "critical_multiplier_re": self.critical_multiplier.real,
                "critical_multiplier_im": self.critical_multiplier.imag}


@dataclass
class ContinuationResult:
    parameter: str
    points: list[ContinuationPoint]
    stability_lost_at: float | None       # first value (in sweep order) whose gait is unstable
    gait_lost_at: float | None            # first value without a gait
    summary: str

    def stable_range(self) -> tuple[float, float] | None:
        values = [p.value for p in self.points if p.stable]
        return (min(values), max(values)) if values else None

    def to_dict(self) -> dict[str, Any]:
        rng = self.stable_range()
        return {"parameter": self.parameter, "stability_lost_at": self.stability_lost_at,
                "gait_lost_at": self.gait_lost_at, "stable_range": list(rng) if rng else None,
                "summary": self.summary,
                "points": [dict(p.to_row(), message=p.message, exponents_per_s=p.exponents,
                                fixed_point=p.fixed_point) for p in self.points]}


def _point(value: float, outcome: lc.CycleOutcome) -> ContinuationPoint:
    c = outcome.cycle
    if c is None:
        return ContinuationPoint(value, outcome.status, outcome.message)
    mu = lc.nontrivial_multipliers(c.poincare_multipliers)
    k = int(np.argmax(np.abs(mu)))
    return ContinuationPoint(value, outcome.status, outcome.message, c.period, c.step_length, c.hip_velocity,
                             float(np.abs(mu[k])), complex(mu[k]), c.floquet_exponents.tolist(),
                             c.fixed_point.tolist())


def _kind(mu: complex) -> str:
    if abs(mu.imag) > 1e-6 * abs(mu):
        return "a complex pair (Neimark-Sacker)"
    return "through -1 (period doubling)" if mu.real < 0 else "through +1 (fold)"


def continue_cycle(params: WalkerParams, parameter: str, stop: float, state: np.ndarray,
                   support: tuple[int, bool] | None = None, *, step: float, min_step: float | None = None,
                   settings: lc.CycleSettings = lc.CycleSettings(rtol_monodromy=1e-10),
                   on_section: bool = False, stop_when_lost: bool = True,
                   progress: Callable[[ContinuationPoint], None] | None = None) -> ContinuationResult:
    """Sweep ``parameter`` from its value in ``params`` to ``stop`` in steps of ``step`` (SI units).

    The first cycle is searched from ``state`` (walked ``settings.settle_steps`` steps first unless
    ``on_section``). Each point has its own wall-time limit (settings.wall_time_limit).
    """
    name = parameter_field(parameter)
    start = float(getattr(params, name))
    if not (step > 0 and math.isfinite(step)):
        raise ValueError(f"step must be a positive number, got {step}")
    direction = 1.0 if stop >= start else -1.0
    min_step = step / 16.0 if min_step is None else float(min_step)
    points: list[ContinuationPoint] = []
    history: list[tuple[float, np.ndarray]] = []
    value = start
    h = step
    stability_lost = gait_lost = None
    first = True
    while True:
        try:
            p = dataclasses.replace(params, **{name: value})
        except ParameterError as exc:
            points.append(ContinuationPoint(value, "invalid", str(exc)))
            gait_lost = value
            break
        if first:
            outcome = lc.find_limit_cycle(p, state, support, settings, on_section=on_section)
        else:
            guess = history[-1][1].copy()
            if len(history) >= 2:      # secant predictor
                (v0, u0), (v1, u1) = history[-2], history[-1]
                guess = u1 + (u1 - u0) * (value - v1) / (v1 - v0)
            outcome = lc.find_limit_cycle(p, guess, (0, True), settings, on_section=True)
            if not outcome.found and len(history) >= 2:
                outcome = lc.find_limit_cycle(p, history[-1][1], (0, True), settings, on_section=True)
        point = _point(value, outcome)
        if not point.found and not first and h > min_step * (1 + 1e-9):
            value -= direction * h        # retry closer to the last gait
            h *= 0.5
            value += direction * h
            continue
        points.append(point)
        if progress is not None:
            progress(point)
        if not point.found:
            gait_lost = value
            break
        history.append((value, np.array(point.fixed_point)))
        if not point.stable and stability_lost is None:
            stability_lost = value
            if stop_when_lost:
                break
        first = False
        h = min(step, 2.0 * h)
        if direction * (stop - value) <= 1e-12 * max(1.0, abs(stop)):
            break
        value = value + direction * h
        if direction * (value - stop) > 0:
            value = stop
    summary = _summary(parameter, start, stop, points, stability_lost, gait_lost)
    return ContinuationResult(parameter, points, stability_lost, gait_lost, summary)


def _summary(parameter: str, start: float, stop: float, points: list[ContinuationPoint],
             stability_lost: float | None, gait_lost: float | None) -> str:
    stable = [p.value for p in points if p.stable]
    parts = [f"{parameter} from {start:g} towards {stop:g}: {len(points)} points"]
    if stable:
        parts.append(f"stable gait for {parameter} in [{min(stable):g}, {max(stable):g}]")
    if stability_lost is not None:
        p = next(p for p in points if p.value == stability_lost)
        parts.append(f"stability lost at {parameter} = {stability_lost:g}: multiplier {p.critical_multiplier:.4f} "
                     f"left the unit circle {_kind(p.critical_multiplier)}")
    if gait_lost is not None:
        p = points[-1]
        parts.append(f"gait lost at {parameter} = {gait_lost:g}: {p.message}")
    if stability_lost is None and gait_lost is None:
        parts.append("stable to the end of the sweep")
    return "; ".join(parts)
