"""The walker's side of the basin study (thesis 4.3, 5.5.2): points of interest, the stance-leg state
adjustment (4.15)-(4.19), and the stability oracle on the Poincare section.

Points of interest (Table 4.1, figure 4.4). The OCR of Table 4.1 keeps only the markers' kind ("theta = 0",
"theta_dot = 0") and that POI 1-4 belong to the swing leg and 5-8 to the stance leg (5.5.2, footnote).
Read here as four events of every step, on the leg angle phase portrait in the order a leg meets them:

    E1  the swing leg at its rearmost angle   (theta_dot_sw = 0, rising: just after lift-off)
    E2  the swing leg vertical                (theta_sw = 0, rising)
    E3  the stance leg vertical               (theta_st = 0, falling)
    E4  the swing leg at its foremost angle   (theta_dot_sw = 0, falling: before heel strike)

POI k (k = 1..4) is event E_k with the swing leg's angle and velocity offset; POI k+4 is the same event with
the stance leg's offset (through (4.15)-(4.19), so the stance foot's contact forces do not change).

Stability (5.5.2): the POI's event is the Poincare section; a perturbed state is stable when at a later
crossing all states but x are within ``tolerance`` (1e-3) of the cycle's state there. States are compared
by role (swing/stance leg) and per physical swing leg, so a period-2 gait is compared with its own steps.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from walker_sim import hunt_crossley as hc
from walker_sim.params import WalkerParams
from walker_sim.simulation import Simulator

#: the four events of a step: (quantity, leg role, crossing direction)
EVENTS = {1: ("velocity", "swing", +1), 2: ("angle", "swing", +1), 3: ("angle", "stance", -1),
          4: ("velocity", "swing", -1)}
POINTS_OF_INTEREST = tuple(range(1, 9))

# SAMPLE_COLUMNS indices
_T, _X, _Y, _TH1, _TH2, _XD, _YD, _OM1, _OM2, _Z1, _Z2, _STANCE, _DOUBLE = range(13)


class POIError(ValueError):
    """A point of interest cannot be set up (unknown POI, no gait, the section is never crossed)."""


@dataclass(frozen=True)
class PointOfInterest:
    index: int                  # 1..8
    event: int                  # 1..4: E_k above
    perturbed_leg: str          # "swing" | "stance"

    @property
    def description(self) -> str:
        q, role, direction = EVENTS[self.event]
        what = {"velocity": "theta_dot", "angle": "theta"}[q]
        return (f"POI {self.index}: {what}_{'sw' if role == 'swing' else 'st'} = 0 "
                f"({'rising' if direction > 0 else 'falling'}), {self.perturbed_leg} leg offset")


def point_of_interest(index: int) -> PointOfInterest:
    if index not in POINTS_OF_INTEREST:
        raise POIError(f"point of interest must be 1..8 (Table 4.1), got {index}")
    return PointOfInterest(index, (index - 1) % 4 + 1, "swing" if index <= 4 else "stance")


# ---------------------------------------------------------------------------------------------------------
# the state adjustment

def stance_adjusted_state(state: np.ndarray, params: WalkerParams, stance_leg: int,
                          angle_offset: float, velocity_offset: float) -> np.ndarray:
    """(4.15)-(4.19): offset the stance leg's angle (rad) and velocity (rad/s) and change y, x_dot, y_dot so
    that the stance foot's penetration (2.15), its rate (2.16) and its slip velocity (2.24) -- hence its
    normal and friction forces -- stay as they were. ``stance_leg`` is 0 or 1."""
    p = params.as_array()
    q = np.array(state, dtype=float)
    i_th, i_om = 2 + stance_leg, 6 + stance_leg
    th, om = q[i_th], q[i_om]
    th_new, om_new = th + angle_offset, om + velocity_offset          # (4.15), (4.16)
    cx, cy = hc.foot_geometry(p, th)
    cx_new, cy_new = hc.foot_geometry(p, th_new)
    q[1] = q[1] - cy + cy_new                                         # (4.17): same penetration y - cy
    q[4] = q[4] + om * cy - om_new * cy_new                           # (4.18): same slip x_dot + om cy
    q[5] = q[5] + om * cx - om_new * cx_new                           # (4.19): same rate y_dot + om cx
    q[i_th], q[i_om] = th_new, om_new
    return q


def perturbed_state(state: np.ndarray, params: WalkerParams, stance_leg: int, poi: PointOfInterest,
                    angle_offset: float, velocity_offset: float) -> np.ndarray:
    """The POI's state with its leg's angle/velocity offset (the swing leg directly, the stance leg by 4.15-4.19)."""
    if poi.perturbed_leg == "stance":
        return stance_adjusted_state(state, params, stance_leg, angle_offset, velocity_offset)
    q = np.array(state, dtype=float)
    swing = 1 - stance_leg
    q[2 + swing] += angle_offset
    q[6 + swing] += velocity_offset
    return q


# ---------------------------------------------------------------------------------------------------------
# section crossings

def _role_state(row: np.ndarray, stance: int) -> np.ndarray:
    """All states but x, by role: y, th_sw, th_st, xd, yd, om_sw, om_st, z_sw, z_st."""
    sw = 1 - stance
    return np.array([row[_Y], row[_TH1 + sw], row[_TH1 + stance], row[_XD], row[_YD], row[_OM1 + sw],
                     row[_OM1 + stance], row[_Z1 + sw], row[_Z1 + stance]])


def _event_value(rows: np.ndarray, event: int) -> np.ndarray:
    q, role, _ = EVENTS[event]
    stance = rows[:, _STANCE].astype(int)
    leg = 1 - stance if role == "swing" else stance
    base = _TH1 if q == "angle" else _OM1
    return rows[np.arange(len(rows)), base + leg]


@dataclass(frozen=True)
class Crossing:
    time: float
    stance: int                 # the stance leg (0/1) at the crossing
    row: np.ndarray             # SAMPLE_COLUMNS row interpolated onto the section


def find_crossings(samples: np.ndarray, event: int, after: float = -math.inf) -> list[Crossing]:
    """Crossings of event E_k, located by cubic (4-sample Lagrange) interpolation of the samples."""
    if len(samples) < 4:
        return []
    _, _, direction = EVENTS[event]
    g = _event_value(samples, event) * direction
    # roles come from the support state machine's stance leg (its "double support" flag is on from
    # mid-swing, when the swing foot may touch, so it does not mark the physical double support)
    same = samples[1:, _STANCE] == samples[:-1, _STANCE]
    idx = np.nonzero((g[:-1] < 0) & (g[1:] >= 0) & same)[0]
    out = []
    for i in idx:
        j0 = min(max(i - 1, 0), len(samples) - 4)
        window = samples[j0:j0 + 4]
        if np.any(window[:, _STANCE] != samples[i, _STANCE]) or np.any(window[:, _DOUBLE] != window[0, _DOUBLE]):
            j0, window = i, samples[i:i + 2]          # next to a support change: linear
        t = window[:, _T]
        gw = g[j0:j0 + len(window)]
        # root of the interpolated event function on [t_i, t_i+1], then every column at that time
        poly = np.polynomial.Polynomial.fit(t - t[0], gw, len(window) - 1)
        roots = [r.real for r in poly.roots() if abs(r.imag) < 1e-12
                 and samples[i, _T] - t[0] - 1e-12 <= r.real <= samples[i + 1, _T] - t[0] + 1e-12]
        dt = samples[i + 1, _T] - samples[i, _T]
        tc = (roots[0] + t[0]) if roots else samples[i, _T] - g[i] * dt / (g[i + 1] - g[i])
        if tc <= after:
            continue
        row = np.empty(samples.shape[1])
        for col in range(samples.shape[1]):
            row[col] = np.polynomial.Polynomial.fit(t - t[0], window[:, col], len(window) - 1)(tc - t[0])
        row[_T], row[_STANCE], row[_DOUBLE] = tc, samples[i, _STANCE], samples[i, _DOUBLE]
        out.append(Crossing(float(tc), int(samples[i, _STANCE]), row))
    return out


# ---------------------------------------------------------------------------------------------------------
# the cycle at a POI

@dataclass
class CycleAtPOI:
    params: WalkerParams
    poi: PointOfInterest
    state: np.ndarray                       # (10,) the cycle's state on the section (x = 0), to perturb
    stance: int                             # its stance leg
    double_support: bool                    # the support state machine's flag there
    section_states: dict[int, np.ndarray]   # swing leg (0/1) -> role state (9,) on the section
    step_period: float                      # s
    drift: float                            # max change of the section state over the last two strides

    def to_dict(self) -> dict[str, Any]:
        return {"poi": self.poi.index, "state": self.state.tolist(), "stance": self.stance,
                "section_states": {str(k): v.tolist() for k, v in self.section_states.items()},
                "step_period": self.step_period, "drift": self.drift, "com_distance": self.params.com_distance}


def cycle_at_poi(params: WalkerParams, poi: PointOfInterest, gait_state: np.ndarray,
                 gait_support: tuple[int, bool] | None, sample_dt: float = 5e-4, strides: int = 3) -> CycleAtPOI:
    """Sample the gait (a state on it, e.g. from :func:`walker_analysis.stability.seed.settle`) on the POI's
    section for a few strides; the last crossing of each swing leg is the cycle's state there."""
    sim = Simulator(params, "hunt_crossley", gait_state, initial_support=gait_support)
    t_end = 0.0
    crossings: list[Crossing] = []
    chunks: list[np.ndarray] = []
    while len(crossings) < 2 * strides + 1 and t_end < 20.0:
        t0, t_end = t_end, t_end + 1.0
        chunks.append(sim.advance(t_end, np.arange(t0, t_end, sample_dt)).samples)
        if sim.fell is not None:
            raise POIError(f"the gait fell while sampling the POI {poi.index} section: {sim.fell}")
        crossings = find_crossings(np.vstack(chunks), poi.event)
    if len(crossings) < 3:
        raise POIError(f"the gait does not cross the POI {poi.index} section ({poi.description}) in {t_end:g} s")
    last = crossings[-1]
    section = {1 - c.stance: _role_state(c.row, c.stance) for c in crossings[-2:]}
    same_leg = [c for c in crossings if c.stance == last.stance]
    drift = float(np.max(np.abs(_role_state(same_leg[-1].row, last.stance)
                                - _role_state(same_leg[-2].row, last.stance))))
    state = last.row[1:11].copy()
    state[0] = 0.0
    period = float(np.mean(np.diff([c.time for c in crossings])))
    return CycleAtPOI(params, poi, state, last.stance, bool(last.row[_DOUBLE] > 0.5), section, period, drift)


# ---------------------------------------------------------------------------------------------------------
# the stability oracle

@dataclass(frozen=True)
class EvaluationLimits:
    tolerance: float = 1e-3          # 5.5.2: all states but x within 1e-3 of the cycle
    max_steps: int = 40              # section crossings before "not converged" counts as unstable
    sim_time: float = 30.0           # simulated-time limit, s
    wall_time: float = 10.0          # wall-time limit, s
    sample_dt: float = 5e-4          # sampling for the section crossings, s
    no_crossing_steps: float = 3.0   # no crossing within this many cycle periods -> "no_crossing"


@dataclass(frozen=True)
class Outcome:
    outcome: str                     # "stable" | "fell" | "not_converged" | "no_crossing" | "sim_time" | "wall_time"
    step: int                        # section crossings (steps) done
    distance: float                  # last max |state - cycle| on the section (nan if none)
    message: str = ""

    @property
    def stable(self) -> bool:
        return self.outcome == "stable"

    def to_dict(self) -> dict[str, Any]:
        return {"outcome": self.outcome, "step": self.step, "distance": self.distance, "message": self.message}


def evaluate_offset(cycle: CycleAtPOI, angle_offset: float, velocity_offset: float,
                    limits: EvaluationLimits = EvaluationLimits()) -> Outcome:
    """Simulate from the cycle's POI state with the leg offset by (rad, rad/s) and judge it on the section."""
    start = perturbed_state(cycle.state, cycle.params, cycle.stance, cycle.poi, angle_offset, velocity_offset)
    wall0 = time.perf_counter()
    try:
        sim = Simulator(cycle.params, "hunt_crossley", start, initial_support=(cycle.stance, cycle.double_support))
    except ValueError as exc:
        return Outcome("fell", 0, math.nan, f"bad initial state: {exc}")
    samples = np.zeros((0, 13))
    chunk = max(0.05, 0.5 * cycle.step_period)
    t, last_cross_t, steps, distance = 0.0, 0.0, 0, math.nan
    while True:
        t_next = t + chunk
        adv = sim.advance(t_next, np.arange(t, t_next, limits.sample_dt) + limits.sample_dt)
        # keep a few samples of the previous chunk so a crossing at a chunk boundary is found
        samples = np.vstack([samples[-4:], adv.samples])
        for c in find_crossings(samples, cycle.poi.event, after=last_cross_t + 1e-9):
            last_cross_t = c.time
            steps += 1
            ref = cycle.section_states.get(1 - c.stance, next(iter(cycle.section_states.values())))
            distance = float(np.max(np.abs(_role_state(c.row, c.stance) - ref)))
            if distance <= limits.tolerance:
                return Outcome("stable", steps, distance)
            if steps >= limits.max_steps:
                return Outcome("not_converged", steps, distance,
                               f"still {distance:.2e} from the cycle after {steps} steps")
        t = sim.time
        if sim.fell is not None:
            return Outcome("fell", steps, distance, f"fell at step {steps}: {sim.fell}")
        if t - last_cross_t > limits.no_crossing_steps * cycle.step_period:
            return Outcome("no_crossing", steps, distance,
                           f"the section was not crossed for {t - last_cross_t:.2f} s (after step {steps})")
        if t >= limits.sim_time:
            return Outcome("sim_time", steps, distance, f"simulated-time limit {limits.sim_time:g} s reached")
        if time.perf_counter() - wall0 > limits.wall_time:
            return Outcome("wall_time", steps, distance, f"wall-time limit {limits.wall_time:g} s reached")


@dataclass
class SectionOracle:
    """``stable(point)`` for :func:`walker_analysis.stability.basin.find_edge`: point = (leg angle [rad],
    leg angular velocity [rad/s]) in absolute terms; the centre is the cycle's own (angle, velocity)."""

    cycle: CycleAtPOI
    limits: EvaluationLimits = EvaluationLimits()
    outcomes: Counter = field(default_factory=Counter)

    @property
    def centre(self) -> np.ndarray:
        leg = self.cycle.stance if self.cycle.poi.perturbed_leg == "stance" else 1 - self.cycle.stance
        return np.array([self.cycle.state[2 + leg], self.cycle.state[6 + leg]])

    def __call__(self, point: np.ndarray) -> bool:
        c = self.centre
        out = evaluate_offset(self.cycle, float(point[0] - c[0]), float(point[1] - c[1]), self.limits)
        self.outcomes[out.outcome] += 1
        return out.stable


# ---------------------------------------------------------------------------------------------------------
# onto the gait of a walker

def gait_state(target: WalkerParams, start: WalkerParams | None = None, start_state: np.ndarray | None = None,
               start_support: tuple[int, bool] | None = None, *, settle_steps: int = 30,
               stages: int = 8) -> tuple[np.ndarray, tuple[int, bool]]:
    """A heel-strike state on ``target``'s gait (as Simulator.handoff gives it).

    The target itself (no ``start``, or an equal one): walked from ``start_state`` (default: its own initial
    condition, else Table 5.1's (5.1)) for ``settle_steps``. A ``start`` differing in one parameter (a CoM
    position of Table 5.6): the limit cycle by Newton continuation in that parameter
    (:func:`.continuation.gait_by_continuation`) from the nearest gait already found in this process, else
    from ``start``'s gait walked as above; the returned state is the cycle's fixed point on the heel-strike
    section, support (leg 1, double). Only if that fails, continuation (5.2) by walking in ``stages`` stages.
    Raises POIError (with every reason) when no gait is reached.
    """
    from walker_sim.continuation import continue_gait

    from . import continuation as C

    base = start or target
    if base is target or np.array_equal(base.as_array(), target.as_array()):
        return _settled(base, start_state, start_support, settle_steps)
    reasons = []
    state: np.ndarray | None = None
    support: tuple[int, bool] | None = None
    try:
        name = C.differing_field(base, target)
    except ValueError as exc:
        name = None
        reasons.append(str(exc))
    if name is not None:
        if C.nearest_gait(target, name) is None:
            state, support = _settled(base, start_state, start_support, settle_steps)
        try:
            cycle = C.gait_by_continuation(target, base, state, support)
            return cycle.fixed_point.copy(), (0, True)
        except C.GaitNotFound as exc:
            reasons.append(f"Newton continuation: {exc}")
    if state is None:
        state, support = _settled(base, start_state, start_support, settle_steps)
    result = continue_gait(base, target, initial_state=state, initial_support=support,
                           stages=stages, steps_per_stage=settle_steps)
    if result.fell is not None or result.support is None:
        reasons.append(f"walking in {stages} stages: {result.fell}")
        raise POIError(f"no gait at {target.name} (b = {target.com_distance:g} m) by continuation from "
                       f"b = {base.com_distance:g} m: " + "; ".join(reasons))
    return result.state, result.support


def _settled(base: WalkerParams, start_state: np.ndarray | None, start_support: tuple[int, bool] | None,
             settle_steps: int) -> tuple[np.ndarray, tuple[int, bool]]:
    from walker_sim.params import load_params

    from .seed import SeedError, seed_from_params, settle
    if start_state is None:
        start_state = (base.initial_state_hunt_crossley if base.initial_state_hunt_crossley is not None
                       else load_params("table5_1").initial_state_hunt_crossley)
    try:
        seed = settle(seed_from_params(base, state=start_state, support=start_support), steps=settle_steps)
    except SeedError as exc:
        raise POIError(str(exc)) from exc
    assert seed.support is not None
    return seed.state, seed.support
