"""Following the gait while one parameter moves (thesis 5.2, done there by hand), with its stability.

Natural-parameter continuation with step-size control: at each parameter value the limit cycle is found by
Newton shooting (:mod:`.limit_cycle`) from a secant prediction through the last two cycles (the previous
cycle alone at the start). A step is rejected, and retried from the last good cycle with half the step
(down to ``min_step``), when Newton fails, when the parameter value is outside its valid range, or when the
converged cycle lies farther than ``max_jump`` from the prediction (a jump onto another branch); after a
success the step grows again (x1.5, up to ``max_step``). Reported: where the gait loses stability (a
nontrivial multiplier of the heel-strike map leaving the unit circle: through -1 a period doubling, through +1
a fold) or where the sweep had to stop (no gait, a branch end, the end of the parameter's range), always with
the last good cycle.

:func:`gait_by_continuation` is what the studies use to get onto a walker's gait: it continues from the
nearest gait in a :class:`GaitCache` it is given (a sweep over the CoM positions of Table 5.6 may go b by b)
or from a base walker's gait.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from walker_sim.params import ARRAY_FIELDS, ParameterError, WalkerParams

from ..cycle import limit_cycle as lc
from ..errors import WalkerStabilityError

#: Short names accepted for the swept parameter (thesis symbols)
ALIASES = {
    "b": "com_distance",
    "r_g": "radius_of_gyration",
    "rg": "radius_of_gyration",
    "gamma": "ramp_angle",
    "M": "hip_mass",
    "m": "leg_mass",
    "l": "leg_length",
    "rho": "foot_radius",
    "mu_s": "static_friction",
    "mu_c": "coulomb_friction",
    "k_s": "contact_stiffness",
    "k_d": "contact_damping",
}


def parameter_field(name: str) -> str:
    """The WalkerParams field of a parameter name or alias (SI units: m, kg, rad...)."""
    fieldname = ALIASES.get(name, name)
    if fieldname not in ARRAY_FIELDS:
        raise ParameterError(
            "parameter",
            f"unknown parameter {name!r}: one of {', '.join(sorted(ALIASES))} or a field of {', '.join(ARRAY_FIELDS)}",
        )
    return fieldname


@dataclass
class ContinuationPoint:
    value: float  # the swept parameter, SI
    status: str  # CycleOutcome.status
    message: str
    period: float = math.nan  # s
    step_length: float = math.nan  # m
    hip_velocity: float = math.nan  # m/s
    max_multiplier: float = math.nan  # largest |mu| of the nontrivial Poincare multipliers
    critical_multiplier: complex = complex(math.nan, math.nan)
    exponents: list[float] = field(default_factory=list)  # 1/s
    fixed_point: list[float] = field(default_factory=list)
    cycle: lc.LimitCycle | None = field(default=None, repr=False)  # the converged cycle itself

    @property
    def found(self) -> bool:
        return self.status == "converged"

    @property
    def stable(self) -> bool:
        return self.found and self.max_multiplier < 1.0

    def to_row(self) -> dict[str, Any]:
        return {
            "value": self.value,
            "status": self.status,
            "stable": self.stable,
            "period_s": self.period,
            "step_length_m": self.step_length,
            "hip_velocity_m_s": self.hip_velocity,
            "max_abs_multiplier": self.max_multiplier,
            "critical_multiplier_re": self.critical_multiplier.real,
            "critical_multiplier_im": self.critical_multiplier.imag,
        }


@dataclass
class ContinuationResult:
    parameter: str
    points: list[ContinuationPoint]
    stability_lost_at: float | None  # first value (in sweep order) whose gait is unstable
    gait_lost_at: float | None  # first value without a gait
    summary: str
    stop_reason: str = ""  # why the sweep ended (reached the end, stability lost, no gait, range)

    @property
    def last_good(self) -> ContinuationPoint | None:
        """The last converged cycle of the sweep (None if not even the first was found)."""
        found = [p for p in self.points if p.found]
        return found[-1] if found else None

    def stable_range(self) -> tuple[float, float] | None:
        values = [p.value for p in self.points if p.stable]
        return (min(values), max(values)) if values else None

    def to_dict(self) -> dict[str, Any]:
        rng = self.stable_range()
        return {
            "parameter": self.parameter,
            "stability_lost_at": self.stability_lost_at,
            "gait_lost_at": self.gait_lost_at,
            "stable_range": list(rng) if rng else None,
            "summary": self.summary,
            "stop_reason": self.stop_reason,
            "last_good_value": self.last_good.value if self.last_good else None,
            "points": [
                dict(p.to_row(), message=p.message, exponents_per_s=p.exponents, fixed_point=p.fixed_point)
                for p in self.points
            ],
        }


def _point(value: float, outcome: lc.CycleOutcome) -> ContinuationPoint:
    c = outcome.cycle
    if c is None:
        return ContinuationPoint(value, outcome.status, outcome.message)
    mu = lc.nontrivial_multipliers(c.poincare_multipliers)
    k = int(np.argmax(np.abs(mu)))
    return ContinuationPoint(
        value,
        outcome.status,
        outcome.message,
        c.period,
        c.step_length,
        c.hip_velocity,
        float(np.abs(mu[k])),
        complex(mu[k]),
        c.floquet_exponents.tolist(),
        c.fixed_point.tolist(),
        c,
    )


def _kind(mu: complex) -> str:
    if abs(mu.imag) > 1e-6 * abs(mu):
        return "a complex pair (Neimark-Sacker)"
    return "through -1 (period doubling)" if mu.real < 0 else "through +1 (fold)"


#: State components whose jump from the prediction tells a branch change: theta1, theta2 [rad], their rates [rad/s]
JUMP_STATES = (2, 3, 6, 7)


def continue_cycle(
    params: WalkerParams,
    parameter: str,
    stop: float,
    state: np.ndarray,
    support: tuple[int, bool] | None = None,
    *,
    step: float,
    min_step: float | None = None,
    max_step: float | None = None,
    max_jump: float = 0.1,
    settings: lc.CycleSettings = lc.CycleSettings(rtol_monodromy=1e-10),
    on_section: bool = False,
    stop_when_lost: bool = True,
    wall_time_limit: float | None = None,
    progress: Callable[[ContinuationPoint], None] | None = None,
) -> ContinuationResult:
    """Sweep ``parameter`` from its value in ``params`` to ``stop``, first step ``step`` (SI units).

    The first cycle is searched from ``state`` (walked ``settings.settle_steps`` steps first unless
    ``on_section``). Each Newton search has its own wall-time limit (settings.wall_time_limit). ``max_jump``:
    the largest distance (rad, rad/s) of a converged cycle from its prediction accepted as the same branch.
    ``wall_time_limit``: for the whole sweep, s (None: no limit).
    """
    name = parameter_field(parameter)
    start = float(getattr(params, name))
    if not (step > 0 and math.isfinite(step)):
        raise ValueError(f"step must be a positive number, got {step}")
    direction = 1.0 if stop >= start else -1.0
    min_step = step / 16.0 if min_step is None else float(min_step)
    max_step = step if max_step is None else float(max_step)
    points: list[ContinuationPoint] = []
    history: list[tuple[float, np.ndarray]] = []
    stability_lost = gait_lost = None
    stop_reason = ""
    deadline = math.inf if wall_time_limit is None else time.monotonic() + float(wall_time_limit)

    def limited() -> lc.CycleSettings:
        left = deadline - time.monotonic()
        return settings if left >= settings.wall_time_limit else dataclasses.replace(settings, wall_time_limit=left)

    def record(point: ContinuationPoint) -> None:
        points.append(point)
        if progress is not None:
            progress(point)

    first = _point(start, lc.find_limit_cycle(params, state, support, limited(), on_section=on_section))
    record(first)
    if not first.found:
        gait_lost = start
        stop_reason = f"no gait at the start, {parameter} = {start:g}: {first.message}"
    else:
        history.append((start, np.array(first.fixed_point)))
        if not first.stable:
            stability_lost = start
            stop_reason = f"stability lost at {parameter} = {start:g}" if stop_when_lost else ""
    h = min(step, max_step)
    while gait_lost is None and not (stability_lost is not None and stop_when_lost):
        last = history[-1][0]
        if direction * (stop - last) <= 1e-12 * max(1.0, abs(stop)):
            stop_reason = f"reached {parameter} = {stop:g}"
            break
        value = stop if direction * (last + direction * h - stop) >= 0 else last + direction * h
        if time.monotonic() >= deadline:
            record(ContinuationPoint(value, "timeout", f"wall-time limit of {wall_time_limit:g} s for the sweep"))
            stop_reason = (
                f"stopped at {parameter} = {value:g}: wall-time limit of {wall_time_limit:g} s reached; "
                f"the last good cycle is at {parameter} = {last:g}"
            )
            gait_lost = value
            break
        point = _try_point(params, name, value, history, limited(), max_jump)
        if not point.found:
            if abs(value - last) > min_step * (1 + 1e-9) and time.monotonic() < deadline:
                h = 0.5 * abs(value - last)  # retry closer to the last good cycle
                continue
            record(point)
            good = points[-2] if len(points) >= 2 else None
            stop_reason = (
                f"stopped at {parameter} = {value:g} ({point.status}): {point.message}; "
                f"the last good cycle is at {parameter} = {last:g}"
                + (f" (T = {good.period:.5f} s)" if good is not None and good.found else "")
            )
            if point.status != "out_of_range":
                gait_lost = value
            break
        record(point)
        history.append((value, np.array(point.fixed_point)))
        if not point.stable and stability_lost is None:
            stability_lost = value
            if stop_when_lost:
                stop_reason = f"stability lost at {parameter} = {value:g}"
        h = min(max_step, 1.5 * abs(value - last))
    summary = _summary(parameter, start, stop, points, stability_lost, gait_lost, stop_reason)
    return ContinuationResult(parameter, points, stability_lost, gait_lost, summary, stop_reason)


def _try_point(
    params: WalkerParams,
    name: str,
    value: float,
    history: list[tuple[float, np.ndarray]],
    settings: lc.CycleSettings,
    max_jump: float,
) -> ContinuationPoint:
    """The cycle at ``value`` predicted from ``history``; a typed failure (out_of_range, branch_jump, ...)."""
    try:
        p = params.replace(**{name: value})
    except ParameterError as exc:
        return ContinuationPoint(value, "out_of_range", f"outside the parameter's range: {exc}")
    guesses = [history[-1][1].copy()]
    if len(history) >= 2:  # secant predictor first, the last cycle as it is if that fails
        (v0, u0), (v1, u1) = history[-2], history[-1]
        guesses.insert(0, u1 + (u1 - u0) * (value - v1) / (v1 - v0))
    point = ContinuationPoint(value, "diverged", "no gait found")
    for guess in guesses:
        point = _point(value, lc.find_limit_cycle(p, guess, (0, True), settings, on_section=True))
        if point.found:
            jump = float(np.max(np.abs(np.asarray(point.fixed_point)[list(JUMP_STATES)] - guess[list(JUMP_STATES)])))
            if jump <= max_jump:
                return point
            point = ContinuationPoint(
                value,
                "branch_jump",
                f"the cycle found is {jump:.3g} (rad, rad/s) from the prediction, more than "
                f"{max_jump:g}: another branch (or a fold of this one)",
            )
    return point


# ---------------------------------------------------------------------------------------------------------
# onto a walker's gait from the nearest gait already found


class GaitCache:
    """Gaits found so far: (parameter array, fixed point on the heel-strike section), the newest ``limit``.

    Passed to :func:`gait_by_continuation` (and ``poi.gait_state``) to start from the nearest gait found before;
    a fresh cache makes a result depend on its arguments only (a seed 3e-12 different moves verdicts at a
    basin's edge, so every basin gets its own)."""

    def __init__(self, limit: int = 256) -> None:
        self.limit = limit
        self._found: list[tuple[np.ndarray, np.ndarray]] = []

    def __len__(self) -> int:
        return len(self._found)

    def remember(self, params: WalkerParams, fixed_point: np.ndarray) -> None:
        """Keep a converged cycle (canonical heel-strike state) for :meth:`nearest`."""
        self._found.append((params.as_array(), np.array(fixed_point, dtype=float)))
        del self._found[: -self.limit]

    def nearest(self, target: WalkerParams, parameter: str) -> tuple[float, np.ndarray] | None:
        """The kept gait of a walker equal to ``target`` in every field but ``parameter`` whose value is the
        nearest to the target's: (its value, its fixed point), or None."""
        name = parameter_field(parameter)
        k = ARRAY_FIELDS.index(name)
        t = target.as_array()
        others = np.arange(t.size) != k
        best = None
        for arr, fp in self._found:
            if np.allclose(arr[others], t[others], rtol=1e-12, atol=0.0):
                if best is None or abs(arr[k] - t[k]) < abs(best[0] - t[k]):
                    best = (float(arr[k]), fp)
        return best


def differing_field(a: WalkerParams, b: WalkerParams) -> str | None:
    """The one numeric field in which two walkers differ (None if equal); ValueError if several differ."""
    names = [f for f in ARRAY_FIELDS if not math.isclose(getattr(a, f), getattr(b, f), rel_tol=1e-12, abs_tol=0.0)]
    if len(names) > 1:
        raise ValueError(f"the walkers differ in {', '.join(names)}: continuation follows one parameter")
    return names[0] if names else None


class GaitNotFound(WalkerStabilityError, RuntimeError):
    """No gait by continuation; the message says where the continuation stopped and why."""

    def __init__(self, message: str, result: ContinuationResult | None = None):
        super().__init__(message)
        self.result = result


def gait_by_continuation(
    target: WalkerParams,
    base: WalkerParams,
    base_state: np.ndarray | None = None,
    base_support: tuple[int, bool] | None = None,
    *,
    step: float | None = None,
    settings: lc.CycleSettings = lc.CycleSettings(rtol_monodromy=1e-9),
    wall_time_limit: float | None = 300.0,
    cache: GaitCache | None = None,
) -> lc.LimitCycle:
    """The gait of ``target`` by continuation in the one parameter where it differs from ``base``.

    Starts from the nearest gait in ``cache`` (a neighbour already found; None: an empty cache) or else from
    ``base``'s gait searched near ``base_state`` (a state at a heel strike, e.g. Simulator.handoff, walked
    ``settings.settle_steps`` first). ``step`` [SI] defaults to 10 % of the parameter's value. Every converged cycle is
    kept in ``cache``. Raises GaitNotFound with the continuation's reason.
    """
    if cache is None:
        cache = GaitCache()
    name = differing_field(base, target) or "com_distance"
    goal = float(getattr(target, name))
    near = cache.nearest(target, name)
    sup: tuple[int, bool] | None
    if near is not None:
        value, fp = near
        start, state, sup, on_section = target.replace(**{name: value}), fp, (0, True), True
    else:
        if base_state is None:
            raise GaitNotFound(f"no gait of {base.name} to start from: give a state on it")
        start, state, sup, on_section = base, np.asarray(base_state, float), base_support, False
    here = float(getattr(start, name))
    scale = max(abs(here), abs(goal))
    distance = abs(goal - here)
    h = step if step is not None else max(min(distance, 0.1 * scale), 1e-12)
    result = continue_cycle(
        start,
        name,
        goal,
        state,
        sup,
        step=h,
        max_step=max(h, 0.25 * scale),
        min_step=h / 64.0,
        settings=settings,
        on_section=on_section,
        stop_when_lost=False,
        wall_time_limit=wall_time_limit,
    )
    for p in result.points:
        if p.found:
            cache.remember(start.replace(**{name: p.value}), np.array(p.fixed_point))
    last = result.points[-1]
    if not (last.found and math.isclose(last.value, goal, rel_tol=1e-12, abs_tol=1e-15)):
        raise GaitNotFound(
            f"no gait of {target.name} at {name} = {goal:g} by continuation from "
            f"{name} = {float(getattr(start, name)):g}: {result.stop_reason}",
            result,
        )
    assert last.cycle is not None
    return last.cycle


def _summary(
    parameter: str,
    start: float,
    stop: float,
    points: list[ContinuationPoint],
    stability_lost: float | None,
    gait_lost: float | None,
    stop_reason: str = "",
) -> str:
    stable = [p.value for p in points if p.stable]
    parts = [f"{parameter} from {start:g} towards {stop:g}: {len(points)} points"]
    if stable:
        parts.append(f"stable gait for {parameter} in [{min(stable):g}, {max(stable):g}]")
    if stability_lost is not None:
        p = next(p for p in points if p.value == stability_lost)
        parts.append(
            f"stability lost at {parameter} = {stability_lost:g}: multiplier {p.critical_multiplier:.4f} "
            f"left the unit circle {_kind(p.critical_multiplier)}"
        )
    if gait_lost is not None:
        p = points[-1]
        parts.append(f"gait lost at {parameter} = {gait_lost:g}: {p.message}")
    elif points and points[-1].status == "out_of_range":
        parts.append(stop_reason)
    if stability_lost is None and gait_lost is None and not (points and points[-1].status == "out_of_range"):
        parts.append("stable to the end of the sweep")
    return "; ".join(parts)
