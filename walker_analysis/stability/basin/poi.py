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

import bisect
import dataclasses
import math
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np

from walker_sim import hunt_crossley as hc
from walker_sim.params import WalkerParams
from walker_sim.simulation import Simulator

from ..errors import WalkerStabilityError
from .saddle import TIGHT_RTOL, SaddleRegion, central_jacobian, saddle_region, seed_from_crossings, seeds_along_mode

if TYPE_CHECKING:
    from ..continuation import follow as C

#: the four events of a step: (quantity, leg role, crossing direction)
EVENTS = {
    1: ("velocity", "swing", +1),
    2: ("angle", "swing", +1),
    3: ("angle", "stance", -1),
    4: ("velocity", "swing", -1),
}
POINTS_OF_INTEREST = tuple(range(1, 9))

# SAMPLE_COLUMNS indices
_T, _X, _Y, _TH1, _TH2, _XD, _YD, _OM1, _OM2, _Z1, _Z2, _STANCE, _DOUBLE = range(13)


class POIError(WalkerStabilityError, ValueError):
    """A point of interest cannot be set up (unknown POI, no gait, the section is never crossed)."""


@dataclass(frozen=True)
class PointOfInterest:
    index: int  # 1..8
    event: int  # 1..4: E_k above
    perturbed_leg: str  # "swing" | "stance"

    @property
    def description(self) -> str:
        q, role, direction = EVENTS[self.event]
        what = {"velocity": "theta_dot", "angle": "theta"}[q]
        return (
            f"POI {self.index}: {what}_{'sw' if role == 'swing' else 'st'} = 0 "
            f"({'rising' if direction > 0 else 'falling'}), {self.perturbed_leg} leg offset"
        )


def point_of_interest(index: int) -> PointOfInterest:
    if index not in POINTS_OF_INTEREST:
        raise POIError(f"point of interest must be 1..8 (Table 4.1), got {index}")
    return PointOfInterest(index, (index - 1) % 4 + 1, "swing" if index <= 4 else "stance")


# ---------------------------------------------------------------------------------------------------------
# the state adjustment


def stance_adjusted_state(
    state: np.ndarray, params: WalkerParams, stance_leg: int, angle_offset: float, velocity_offset: float
) -> np.ndarray:
    """(4.15)-(4.19): offset the stance leg's angle (rad) and velocity (rad/s) and change y, x_dot, y_dot so
    that the stance foot's penetration (2.15), its rate (2.16) and its slip velocity (2.24) -- hence its
    normal and friction forces -- stay as they were. ``stance_leg`` is 0 or 1."""
    p = params.as_array()
    q = np.array(state, dtype=float)
    i_th, i_om = 2 + stance_leg, 6 + stance_leg
    th, om = q[i_th], q[i_om]
    th_new, om_new = th + angle_offset, om + velocity_offset  # (4.15), (4.16)
    cx, cy = hc.foot_geometry(p, th)
    cx_new, cy_new = hc.foot_geometry(p, th_new)
    q[1] = q[1] - cy + cy_new  # (4.17): same penetration y - cy
    q[4] = q[4] + om * cy - om_new * cy_new  # (4.18): same slip x_dot + om cy
    q[5] = q[5] + om * cx - om_new * cx_new  # (4.19): same rate y_dot + om cx
    q[i_th], q[i_om] = th_new, om_new
    return q


def perturbed_state(
    state: np.ndarray,
    params: WalkerParams,
    stance_leg: int,
    poi: PointOfInterest,
    angle_offset: float,
    velocity_offset: float,
) -> np.ndarray:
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
    return np.array(
        [
            row[_Y],
            row[_TH1 + sw],
            row[_TH1 + stance],
            row[_XD],
            row[_YD],
            row[_OM1 + sw],
            row[_OM1 + stance],
            row[_Z1 + sw],
            row[_Z1 + stance],
        ]
    )


def _event_value(rows: np.ndarray, event: int) -> np.ndarray:
    q, role, _ = EVENTS[event]
    stance = rows[:, _STANCE].astype(int)
    leg = 1 - stance if role == "swing" else stance
    base = _TH1 if q == "angle" else _OM1
    return rows[np.arange(len(rows)), base + leg]


@dataclass(frozen=True)
class Crossing:
    time: float
    stance: int  # the stance leg (0/1) at the crossing
    row: np.ndarray  # SAMPLE_COLUMNS row interpolated onto the section


def _lagrange_weights(t: np.ndarray, tc: float) -> np.ndarray:
    """Weights w with p(tc) = w @ values for the polynomial through (t_j, values_j) (degree len(t) - 1)."""
    w = np.ones(len(t))
    for j in range(len(t)):
        for m in range(len(t)):
            if m != j:
                w[j] *= (tc - t[m]) / (t[j] - t[m])
    return w


def find_crossings(samples: np.ndarray, event: int, after: float = -math.inf) -> list[Crossing]:
    """Crossings of event E_k, located by cubic (4-sample Lagrange) interpolation of the samples.

    The event function's interpolating cubic is solved on the sample interval where it changes sign (Brent's
    method to 1e-15 s), then every column is interpolated there with the same Lagrange weights (one small
    matrix product instead of a polynomial fit per column: the evaluation's hot path)."""
    from scipy.optimize import brentq

    if len(samples) < 4:
        return []
    _, _, direction = EVENTS[event]
    g = _event_value(samples, event) * direction
    # roles come from the support state machine's stance leg (its "double support" flag is on from
    # mid-swing, when the swing foot may touch, so it does not mark the physical double support)
    same = samples[1:, _STANCE] == samples[:-1, _STANCE]
    idx = np.nonzero((g[:-1] < 0) & (g[1:] >= 0) & same)[0]
    out = []
    for i in idx.tolist():
        j0 = min(max(i - 1, 0), len(samples) - 4)
        window = samples[j0 : j0 + 4]
        if np.any(window[:, _STANCE] != samples[i, _STANCE]) or np.any(window[:, _DOUBLE] != window[0, _DOUBLE]):
            j0, window = i, samples[i : i + 2]  # next to a support change: linear
        t = window[:, _T] - window[0, _T]
        gw = g[j0 : j0 + len(window)]
        a, b = samples[i, _T] - window[0, _T], samples[i + 1, _T] - window[0, _T]
        if g[i + 1] == 0.0:
            tc = float(b)
        else:
            tc = float(brentq(lambda s: float(_lagrange_weights(t, s) @ gw), a, b, xtol=1e-15))  # noqa: B023 (solved in this iteration)
        if tc + window[0, _T] <= after:
            continue
        row = _lagrange_weights(t, tc) @ window
        row[_T], row[_STANCE], row[_DOUBLE] = tc + window[0, _T], samples[i, _STANCE], samples[i, _DOUBLE]
        out.append(Crossing(float(row[_T]), int(samples[i, _STANCE]), row))
    return out


# ---------------------------------------------------------------------------------------------------------
# the cycle at a POI


@dataclass
class CycleAtPOI:
    params: WalkerParams
    poi: PointOfInterest
    state: np.ndarray  # (10,) the cycle's state on the section (x = 0), to perturb
    stance: int  # its stance leg
    double_support: bool  # the support state machine's flag there
    section_states: dict[int, np.ndarray]  # swing leg (0/1) -> role state (9,) on the section
    step_period: float  # s
    drift: float  # max change of the section state over the last two strides
    contraction: ContractionRegion | None = None  # early stable decision, see contraction_region
    saddle: SaddleRegion | None = None  # early verdict next to a period-2 saddle, see saddle_at_cycle

    def to_dict(self) -> dict[str, Any]:
        return {
            "poi": self.poi.index,
            "state": self.state.tolist(),
            "stance": self.stance,
            "section_states": {str(k): v.tolist() for k, v in self.section_states.items()},
            "step_period": self.step_period,
            "drift": self.drift,
            "com_distance": self.params.com_distance,
        }


def cycle_at_poi(
    params: WalkerParams,
    poi: PointOfInterest,
    gait_state: np.ndarray,
    gait_support: tuple[int, bool] | None,
    sample_dt: float = 5e-4,
    strides: int = 3,
) -> CycleAtPOI:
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
    drift = float(
        np.max(np.abs(_role_state(same_leg[-1].row, last.stance) - _role_state(same_leg[-2].row, last.stance)))
    )
    state = last.row[1:11].copy()
    state[0] = 0.0
    period = float(np.mean(np.diff([c.time for c in crossings])))
    return CycleAtPOI(params, poi, state, last.stance, _flag(last.row), section, period, drift)


# ---------------------------------------------------------------------------------------------------------
# the stability oracle


@dataclass(frozen=True)
class EvaluationLimits:
    tolerance: float = 1e-3  # 5.5.2: all states but x within 1e-3 of the cycle
    max_steps: int = 200  # section crossings before "not converged" counts as unstable (5.5.2 has
    #                                  no limit; 40 steps cut the 16 % basins at the contour "within 1e-3 by
    #                                  step 40")
    sim_time: float = 200.0  # simulated-time limit, s
    wall_time: float = 10.0  # wall-time limit, s
    sample_dt: float = 5e-4  # sampling for the section crossings, s ("sampled" method)
    no_crossing_steps: float = 3.0  # no crossing within this many cycle periods -> "no_crossing"
    early_decision: bool = True  # stable as soon as the section state is inside the cycle's contraction
    #                                  region and provably reaches `tolerance` within `max_steps`
    method: str = "section"  # "section": crossings located inside the compiled integrator loop;
    #                                  "sampled": samples every sample_dt, crossings by cubic interpolation of
    #                                  them (the reference evaluation)
    rtol: float = 1e-6  # the integrator's relative tolerance (the simulator's default)

    def __post_init__(self) -> None:
        if self.method not in EVALUATION_METHODS:
            raise ValueError(f"evaluation method must be one of {', '.join(EVALUATION_METHODS)}, got {self.method!r}")
        if not 0.0 < self.rtol < 1e-2:
            raise ValueError(f"rtol must be in (0, 1e-2), got {self.rtol!r}")


EVALUATION_METHODS = ("section", "sampled")
#: the reference verdict the default oracle is validated against (docs/results/figure_5_8): no early decision,
#: sampled crossings, rtol 1e-6, 40 steps and 30 s of simulated time
REFERENCE_LIMITS = EvaluationLimits(early_decision=False, method="sampled", rtol=1e-6, max_steps=40, sim_time=30.0)


@dataclass(frozen=True)
class Outcome:
    outcome: str  # "stable" | "fell" | "not_converged" | "no_crossing" | "sim_time" | "wall_time"
    step: int  # section crossings (steps) done
    distance: float  # last max |state - cycle| on the section (nan if none)
    message: str = ""

    @property
    def stable(self) -> bool:
        return self.outcome == "stable"

    def to_dict(self) -> dict[str, Any]:
        return {"outcome": self.outcome, "step": self.step, "distance": self.distance, "message": self.message}


# ---------------------------------------------------------------------------------------------------------
# early decision: the contraction region of the cycle's linearised Poincare map

#: role-state index of the quantity each event holds at 0 on its section (it is ~0 at every crossing)
_SECTION_COORDINATE = {1: 5, 2: 1, 3: 2, 4: 5}


@dataclass(frozen=True)
class ContractionRegion:
    """A neighbourhood of the cycle's section state in which the step map contracts (a measured margin).

    J: the one-step Poincare map's Jacobian on the section (d: the 8 free role-state deviations; the event's own
    quantity is 0 there), J = V diag(mu) V^-1; the modal norm |d|_V = |W V^-1 d|_2 (W: a positive diagonal
    scale of the modes' coordinates, ``mode_weights``; 1 for the dominant modes), in which the linear map
    contracts by exactly rho = max |mu| per step whatever W, and |d|_inf <= |V W^-1|_2 |d|_V. The full map is F(d) = J d + R(d);
    R is measured, not bounded analytically: over consecutive section states (d_k, d_k+1) of probe trajectories
    (:func:`contraction_region`), with the largest measured ratio q(e) = max |d_k+1|_V / |d_k|_V over
    floor <= |d_k|_V <= e (floor: 10x inside the tolerance, where the ratio is the crossings' noise),

        rate(e) = rho + safety x max(0, q(e) - rho) + margin,

    the linear part exact, the safety factor on the measured nonlinear excess only. ``radius``: the largest
    level with rate < 1, below any level from which a probe fell. From |d|_V = e <= radius the deviation shrinks
    at least as e -> rate(e) e per step (rate is nondecreasing and the state stays inside), which bounds the
    steps to |d|_inf <= tolerance (:meth:`steps_to_tolerance`): the early stable verdict.

    The other way round (:meth:`cannot_converge`): z_D = the dominant modes' coordinates (|mu| = rho) shrink by
    rho per step up to the measured remainder |z_D(d_k+1) - mu_D z_D(d_k)| <= rem(e) (safety x the largest over
    levels <= e), and |d|_inf >= |z_D| / ``dominant_bound``; while the lower bound of |z_D| stays above
    dominant_bound x tolerance the tolerance cannot be reached: the early "not converged" verdict for slow cycles.
    """

    free: tuple[int, ...]  # role-state indices on the section (all but the event's quantity)
    inverse_modes: np.ndarray  # W V^-1, (8, 8) complex
    mode_norm: float  # |V W^-1|_2
    multipliers: np.ndarray  # eigenvalues of J (complex)
    levels: np.ndarray  # e_j: sampled |d_k|_V, increasing, up to radius
    rates: np.ndarray  # rate(e_j), nondecreasing, < 1
    samples: int  # section pairs measured
    dominant: tuple[int, ...] = ()  # the modes with |mu| = rho
    dominant_bound: float = math.inf  # |V^-1 [dominant rows]| as a map from the inf-norm to the 2-norm
    remainders: np.ndarray = field(default_factory=lambda: np.zeros(0))  # rem(e_j), nondecreasing
    mode_weights: np.ndarray | None = None  # the modes' coordinate scales W, folded into inverse_modes (W V^-1)
    also: ContractionRegion | None = None  # the plain modal norm's region, used as well (a union of the two)

    @property
    def radius(self) -> float:
        return float(self.levels[-1]) if len(self.levels) else 0.0

    @property
    def rho(self) -> float:
        return float(np.max(np.abs(self.multipliers)))

    # Index arrays and the levels and rates as Python lists, made once: the evaluation judges every section
    # crossing with these. The arithmetic is the same as with the arrays, bit for bit.
    @cached_property
    def _free_index(self) -> np.ndarray:
        return np.array(self.free, dtype=np.intp)

    @cached_property
    def _dominant_index(self) -> np.ndarray:
        return np.array(self.dominant, dtype=np.intp)

    @cached_property
    def _level_list(self) -> list[float]:
        return [float(e) for e in self.levels]

    @cached_property
    def _rate_list(self) -> list[float]:
        return [float(r) for r in self.rates]

    def coordinates(self, deviation: np.ndarray) -> tuple[np.ndarray, ...]:
        """The modal coordinates W V^-1 d of a role-state deviation in this region's norm, then in ``also``'s
        (when there is one): one matrix product per region and crossing, shared by :meth:`steps_to_tolerance`
        and :meth:`cannot_converge`."""
        own = self._own_coordinates(deviation)
        return (own,) if self.also is None else (own, *self.also.coordinates(deviation))

    def _own_coordinates(self, deviation: np.ndarray) -> np.ndarray:
        return self.inverse_modes @ np.asarray(deviation)[self._free_index]

    def modal_norm(self, deviation: np.ndarray) -> float:
        return float(np.linalg.norm(self._own_coordinates(deviation)))

    def _rate_at(self, e: float) -> tuple[float, int]:
        # bisect_left is np.searchsorted's default side; e is finite here (both callers check e <= radius)
        j = min(bisect.bisect_left(self._level_list, e), len(self._level_list) - 1)
        return self._rate_list[j], j

    def steps_to_tolerance(
        self,
        deviation: np.ndarray,
        tolerance: float,
        limit: int = 1000,
        coordinates: tuple[np.ndarray, ...] | None = None,
    ) -> int:
        """Steps after which |d|_inf <= tolerance is guaranteed by the measured rates; > limit outside the region
        (and outside ``also``, whose bound holds as well: a state inside either stays inside it).
        ``coordinates``: :meth:`coordinates` of ``deviation``, when the caller has them."""
        y = self.coordinates(deviation) if coordinates is None else coordinates
        own = self._steps_to_tolerance(y[0], tolerance, limit)
        return own if self.also is None else min(own, self.also.steps_to_tolerance(deviation, tolerance, limit, y[1:]))

    def _steps_to_tolerance(self, y: np.ndarray, tolerance: float, limit: int) -> int:
        e = float(np.linalg.norm(y))
        if not e <= self.radius:
            return limit + 1
        n = 0
        while self.mode_norm * e > tolerance:
            e *= self._rate_at(e)[0]
            n += 1
            if n > limit:
                return limit + 1
        return n

    def cannot_converge(
        self, deviation: np.ndarray, tolerance: float, steps: int, coordinates: tuple[np.ndarray, ...] | None = None
    ) -> bool:
        """True when |d|_inf > tolerance is guaranteed at each of the next ``steps`` crossings (inside the region,
        or inside ``also``). ``coordinates``: :meth:`coordinates` of ``deviation``, when the caller has them."""
        y = self.coordinates(deviation) if coordinates is None else coordinates
        if self.also is not None and self.also.cannot_converge(deviation, tolerance, steps, y[1:]):
            return True
        e = float(np.linalg.norm(y[0]))
        if not (e <= self.radius and len(self.dominant) and len(self.remainders) == len(self.levels)):
            return False
        z = float(np.linalg.norm(y[0][self._dominant_index]))
        threshold = self.dominant_bound * tolerance
        rho = self.rho
        for _ in range(steps):
            rate, j = self._rate_at(e)
            z = rho * z - float(self.remainders[j])
            e *= rate
            if not z > threshold:
                return False
        return True

    def to_dict(self) -> dict[str, Any]:
        return {
            "max_multiplier": self.rho,
            "radius": self.radius,
            "rate_at_radius": float(self.rates[-1]) if len(self.rates) else math.nan,
            "mode_norm": self.mode_norm,
            "samples": self.samples,
            "mode_scale": float(np.min(self.mode_weights)) if self.mode_weights is not None else 1.0,
            **({"plain_radius": self.also.radius} if self.also is not None else {}),
        }


def _state_from_role(cycle: CycleAtPOI, deviation: np.ndarray) -> np.ndarray:
    """The cycle's section state with a role-state deviation (y, th_sw, th_st, xd, yd, om_sw, om_st, z_sw, z_st)."""
    q = cycle.state.copy()
    st, sw = cycle.stance, 1 - cycle.stance
    for k, i in enumerate((1, 2 + sw, 2 + st, 4, 5, 6 + sw, 6 + st, 8 + sw, 8 + st)):
        q[i] += deviation[k]
    return q


def _flag(row: np.ndarray) -> bool:
    """The support state machine's double-support flag of a SAMPLE_COLUMNS row."""
    return bool(row[_DOUBLE] > 0.5)


def _support(cycle: CycleAtPOI, double_support: bool | None) -> tuple[int, bool]:
    """The initial support of a start on the cycle's section: its stance leg, ``double_support`` or its flag."""
    return cycle.stance, cycle.double_support if double_support is None else bool(double_support)


def _section_crossings(
    cycle: CycleAtPOI, start: np.ndarray, steps: int, limits: EvaluationLimits, double_support: bool | None = None
) -> list[tuple[np.ndarray, bool]]:
    """(role-state deviation from the cycle, double-support flag) at the first ``steps`` section crossings from
    ``start`` (x = 0, the cycle's stance leg, ``double_support`` or the cycle's flag), integrated as the
    evaluation is (``limits.rtol``, compiled crossings)."""
    sim = Simulator(
        cycle.params, "hunt_crossley", start, initial_support=_support(cycle, double_support), rtol=limits.rtol
    )
    out: list[tuple[np.ndarray, bool]] = []
    t_end = (steps + 2) * cycle.step_period
    while len(out) < steps:
        row = sim.next_section_crossing(cycle.poi.event, t_end)
        if row is None:
            break
        if row[_T] < 0.5 * cycle.step_period:  # a crossing at the start itself is not a step
            continue
        out.append((section_deviation(cycle, row, int(row[_STANCE])), _flag(row)))
    return out


def _section_deviations(cycle: CycleAtPOI, start: np.ndarray, steps: int, limits: EvaluationLimits) -> list[np.ndarray]:
    """Role-state deviations from the cycle at the first ``steps`` section crossings from ``start``."""
    return [d for d, _ in _section_crossings(cycle, start, steps, limits)]


def _slow_basis(mu: np.ndarray, modes: np.ndarray, cut: float) -> np.ndarray:
    """Real basis (columns) of the invariant subspace of the modes with |mu| >= cut: Re and Im of each complex
    pair, the real modes as they are."""
    cols = []
    for j in np.argsort(-np.abs(mu)):
        if abs(mu[j]) < cut or mu[j].imag < -1e-12:
            continue
        cols.append(modes[:, j].real)
        if mu[j].imag > 1e-12:
            cols.append(modes[:, j].imag)
    return np.array(cols).T if cols else np.zeros((len(mu), 0))


#: scales tried for the non-dominant slow modes' coordinates in the modal norm (1: the plain modal norm)
MODE_SCALES = (1.0, 0.5, 0.3, 0.2)


def contraction_region(
    cycle: CycleAtPOI,
    limits: EvaluationLimits = EvaluationLimits(),
    *,
    fd_step: float = 1e-5,
    calibration: int = 16,
    directions: int = 48,
    radii: tuple[float, ...] = tuple(np.geomspace(1e-3, 0.3, 10)),
    slow_cut: float = 0.05,
    safety: float = 1.25,
    margin: float = 0.01,
    mode_scales: tuple[float, ...] = MODE_SCALES,
    shell_directions: int = 96,
) -> ContractionRegion | None:
    """The cycle's contraction region (see :class:`ContractionRegion`), or None where none is established.

    J by central differences of the one-step map (16 one-step simulations at rtol <= 1e-9). The rates come from
    consecutive section states |d_k|_V -> |d_k+1|_V of two sets of trajectories, integrated as the evaluation is:

    * the slow subspace probed in every direction: ``directions`` directions (seeded, spread over the sphere)
      of the real invariant subspace of the modes with |mu| >= ``slow_cut`` (the others die within a step:
      after one step every trajectory lies close to that subspace), at each modal radius of ``radii``, two
      steps each;
    * ``calibration`` trajectories (12 steps each) started at the POI with leg offsets from (3e-4 rad,
      3e-3 rad/s) to (0.095 rad, 0.95 rad/s) in directions spread round the circle.

    A probe that falls or stops crossing the section counts as rate infinity at its level, so the region ends
    below the smallest radius from which anything was seen to fail (the measured margin). None when the gait
    is not the same on both legs (a period-2 gait: the one-step map is not the return map), the cycle is not
    stable (rho >= 1), or nothing inside the region was measured.

    The scale of each mode's coordinate is free (V's columns are eigenvectors of any length): the linear part
    contracts by exactly rho in every scaling, the measured nonlinear excess does not. So
    the non-dominant slow modes' coordinates are also tried scaled by each of ``mode_scales`` (figure 5.8: the
    real mode mu = 0.32 carries most of an edge trajectory's deviation, and dies faster than the dominant pair).
    The scale whose region, from the first probes, holds the largest slow-subspace volume (radius^n over the
    scales' product), where that is more than the plain norm's, is probed again on the shell of its radius, in
    ``shell_directions`` directions uniform in its own norm (:func:`_probe_shell`: it also caps the radius at
    the last one every direction passed). The region from all probes, measured in that norm, is then used
    together with the plain one (``also``): a state inside either is decided by that one's bound.
    """
    states = list(cycle.section_states.values())
    if len(states) == 2 and np.max(np.abs(states[0] - states[1])) > 1e-5:
        return None
    free = tuple(i for i in range(9) if i != _SECTION_COORDINATE[cycle.poi.event])
    # the Jacobian at a tight tolerance whatever the evaluation's: central differences of size fd_step need
    # integration errors well below fd_step x the derivatives
    section_map = _free_section_map(cycle, free, limits)

    def one_step(d: np.ndarray) -> np.ndarray | None:
        image = section_map(d, 1, min(limits.rtol, TIGHT_RTOL), cycle.double_support)
        return image[0][0] if image else None

    jac = central_jacobian(one_step, np.zeros(len(free)), fd_step)
    if jac is None:
        return None
    mu, modes = np.linalg.eig(jac)
    rho = float(np.max(np.abs(mu)))
    if not rho < 1.0 or np.linalg.cond(modes) > 1e8:
        return None
    inverse = np.linalg.inv(modes)
    dominant = tuple(int(j) for j in np.nonzero(np.abs(mu) >= rho * (1.0 - 1e-6))[0])
    slow = np.abs(mu) >= slow_cut
    scaled = slow & (np.abs(mu) < rho * (1.0 - 1e-6))  # the non-dominant slow modes
    sequences: list[tuple[np.ndarray, bool]] = []  # modal coordinates z_0..z_n, and "ended early"

    def measure(start: np.ndarray, steps: int, first: np.ndarray | None = None) -> tuple[np.ndarray, bool] | None:
        devs = _section_deviations(cycle, start, steps, limits)
        if first is not None:
            devs = [first] + devs
            steps += 1
        if not devs:
            return None
        sequences.append((np.array([inverse @ d[list(free)] for d in devs]), len(devs) < steps))
        return sequences[-1]

    basis = _slow_basis(mu, modes, slow_cut)
    if basis.shape[1]:
        rng = np.random.default_rng(20261217)
        units = rng.standard_normal((directions, basis.shape[1]))
        units /= np.linalg.norm(units, axis=1)[:, None]
        for u in units:
            d_free = basis @ u
            d_free = d_free / float(np.linalg.norm(inverse @ d_free))
            for e in radii:
                d0 = _role_from_free(free, e * d_free)
                measure(_state_from_role(cycle, d0), 2, d0)
    for k in range(calibration):
        size = 10.0 ** (-3.0 + 2.5 * k / max(1, calibration - 1))
        phi = 2.0 * math.pi * k * 0.618034
        measure(
            perturbed_state(
                cycle.state,
                cycle.params,
                cycle.stance,
                cycle.poi,
                size * 0.3 * math.cos(phi),
                size * 3.0 * math.sin(phi),
            ),
            12,
        )
    if not sequences:
        return None

    def region(weights: np.ndarray, cap: float = math.inf) -> ContractionRegion | None:
        return _region_from(
            sequences, free, inverse, modes, mu, weights, dominant, limits.tolerance, safety, margin, cap
        )

    def volume(r: ContractionRegion | None, weights: np.ndarray) -> float:
        return 0.0 if r is None else r.radius ** int(np.sum(slow)) / float(np.prod(weights[slow]))

    plain = np.ones(len(mu))
    best = region(plain)
    scalings = [np.where(scaled, s, 1.0) for s in mode_scales if s != 1.0] if np.any(scaled) else []
    trials = [(w, region(w)) for w in scalings]
    if trials:
        weights, candidate = max(trials, key=lambda t: volume(t[1], t[0]))
        if candidate is not None and volume(candidate, weights) > volume(best, plain):
            cap = _probe_shell(
                cycle,
                free,
                modes,
                mu,
                slow,
                weights,
                candidate.radius,
                measure,
                rho + (1.0 - margin - rho) / safety,
                shell_directions,
            )
            again = region(weights, cap)
            if again is not None:
                best = dataclasses.replace(again, also=best)
    return best


#: the shell of a scaled region's candidate radius R probed in every direction: these fractions of R. The cap is
#: the last fraction every direction passed, so the steps between fractions are what the cap can lose: with
#: 0.6 -> 0.8 alone, figure 5.8's cap is 0.6 R; with the steps of 0.05 it is 0.7 R (radius 0.0475 -> 0.0554, 384
#: more probes, 0.2 s), which decides its stable points 0.15 crossings sooner on average
SHELL_FRACTIONS = (0.6, 0.65, 0.7, 0.75, 0.8, 0.9, 1.0, 1.1)


def _probe_shell(
    cycle: CycleAtPOI,
    free: tuple[int, ...],
    modes: np.ndarray,
    mu: np.ndarray,
    slow: np.ndarray,
    weights: np.ndarray,
    candidate: float,
    measure: Callable[[np.ndarray, int, np.ndarray], tuple[np.ndarray, bool] | None],
    ratio_limit: float,
    directions: int,
) -> float:
    """The scaled region's cap: ``directions`` directions uniform over the unit sphere of the slow modes' scaled
    coordinates (|W z|_2 = 1, real states), each probed outwards at SHELL_FRACTIONS x ``candidate`` (two steps
    each, as the first probes) until a probe falls, stops crossing, or has a step ratio >= ``ratio_limit``
    (the ratio at which the rate reaches 1). The cap is the smallest last radius passed (infinity if every
    direction passed every radius): between two probed radii of a direction nothing is known, so the region
    may not reach past the last one that passed."""
    rng = np.random.default_rng(20261218)
    slow_index = [int(j) for j in np.nonzero(slow)[0]]
    pairs = {
        j: int(np.argmin(np.abs(mu - np.conj(mu[j])) + (np.arange(len(mu)) == j)))
        for j in slow_index
        if mu[j].imag > 1e-12
    }
    units = []
    for _ in range(directions):
        z = np.zeros(len(mu), dtype=complex)
        for j in slow_index:
            if j in pairs:
                z[j] = complex(*rng.standard_normal(2)) / math.sqrt(2.0)
                z[pairs[j]] = np.conj(z[j])
            elif abs(mu[j].imag) <= 1e-12:
                z[j] = rng.standard_normal()
        z /= float(np.linalg.norm(weights * z))
        units.append(np.real(modes @ z))  # |W V^-1 d| = 1
    # outwards one radius at a time over all directions: the first radius at which any direction fails ends
    # it (the same cap as each direction's own last pass, with fewer probes)
    cap = 0.0
    for fraction in SHELL_FRACTIONS:
        for unit in units:
            d0 = _role_from_free(free, fraction * candidate * unit)
            seq = measure(_state_from_role(cycle, d0), 2, d0)
            if seq is None or seq[1]:
                return cap
            norms = np.linalg.norm(seq[0] * weights[None, :], axis=1)
            if np.any(norms[1:] >= ratio_limit * norms[:-1]):
                return cap
        cap = fraction * candidate
    return math.inf


def _region_from(
    sequences: list[tuple[np.ndarray, bool]],
    free: tuple[int, ...],
    inverse: np.ndarray,
    modes: np.ndarray,
    mu: np.ndarray,
    weights: np.ndarray,
    dominant: tuple[int, ...],
    tolerance: float,
    safety: float,
    margin: float,
    cap: float = math.inf,
) -> ContractionRegion | None:
    """The region measured in the modal norm with coordinates scaled by ``weights`` (|d| = |W V^-1 d|_2):
    the consecutive pairs of every probe sequence, a fall or stop as rate infinity at its last level; no level
    above ``cap``."""
    rho = float(np.max(np.abs(mu)))
    mode_norm = float(np.linalg.norm(modes / weights[None, :], 2))  # |V W^-1|_2
    floor = 0.1 * tolerance / mode_norm
    mu_d = mu[list(dominant)]
    pairs: list[tuple[float, float, float]] = []  # (|d_k|, ratio, dominant-mode remainder)
    for zs, ended in sequences:
        norms = np.linalg.norm(zs * weights[None, :], axis=1)
        for k in range(len(zs) - 1):
            if norms[k] >= floor:
                pairs.append(
                    (
                        float(norms[k]),
                        float(norms[k + 1] / norms[k]),
                        float(np.linalg.norm(zs[k + 1][list(dominant)] - mu_d * zs[k][list(dominant)])),
                    )
                )
        if ended:
            pairs.append((float(norms[-1]), math.inf, math.inf))  # fell or stopped crossing
    if not pairs:
        return None
    pairs.sort()
    levels = np.array([a for a, _, _ in pairs])
    excess = np.maximum.accumulate(np.array([r for _, r, _ in pairs])) - rho
    rates = rho + safety * np.maximum(excess, 0.0) + margin
    remainders = safety * np.maximum.accumulate(np.array([m for _, _, m in pairs]))
    inside = int(np.searchsorted(rates, 1.0))  # rates nondecreasing: the first >= 1 ends the region
    inside = min(inside, int(np.searchsorted(levels, cap, side="right")))
    if inside == 0:
        return None
    rows = np.abs(inverse[list(dominant)])  # the dominant modes keep scale 1
    return ContractionRegion(
        free,
        weights[:, None] * inverse,
        mode_norm,
        mu,
        levels[:inside],
        rates[:inside],
        len(pairs),
        dominant,
        float(np.sqrt(np.sum(np.sum(rows, axis=1) ** 2))),
        remainders[:inside],
        weights,
    )


#: a real multiplier below this (a flip mode this slow) may have the basin bounded by a period-2 saddle
FLIP_MULTIPLIER = -0.6


#: the edge on the first search ray is bisected to this half-bracket [rad/s] (Algorithm 1) before its
#: trajectory is looked at for a 2-cycle it waits at (the waiting lasts ~log(1/distance to the edge) /
#: log(lambda_u) steps)
EDGE_BRACKET = 1e-8
WAIT_STEPS = 60


def saddle_at_cycle(cycle: CycleAtPOI, limits: EvaluationLimits = EvaluationLimits()) -> SaddleRegion | None:
    """The period-2 saddle next to the basin's edge (:mod:`walker_analysis.stability.basin.saddle`), with one branch
    to the gait and one to a fall; else None. Needs the contraction region (its modes and free coordinates).

    First guesses: where the cycle's slowest mode is a flip (a real multiplier <= FLIP_MULTIPLIER), on that
    mode; then (and where it is not a flip) from the trajectory just inside the edge on the tracer's first ray
    (+ the leg's angular velocity), located by Algorithm 1 to EDGE_BRACKET: the crossing at which it comes closest to
    repeating every second step (:func:`walker_analysis.stability.basin.saddle.seed_from_crossings`)."""
    region = cycle.contraction
    if region is None or limits.max_steps < 100:
        return None  # the verdict is "the gait eventually": not for a short step limit
    free = region.free
    plain = dataclasses.replace(limits, early_decision=True)
    section_map = _free_section_map(cycle, free, plain)

    def fate(d: np.ndarray, double_support: bool) -> tuple[bool, int]:
        out = evaluate_state(cycle, _state_from_role(cycle, _role_from_free(free, d)), plain, double_support)
        return out.stable, out.step

    j = int(np.argmax(np.abs(region.multipliers)))
    mu = region.multipliers[j]
    if abs(mu.imag) <= 1e-9 and mu.real <= FLIP_MULTIPLIER:
        unscaled = region.also if region.also is not None else region  # V^-1 as before the scaling
        modes = np.linalg.inv(unscaled.inverse_modes)
        mode = modes[:, j].real / float(np.linalg.norm(modes[:, j].real))
        found = saddle_region(section_map, fate, seeds_along_mode(section_map, mode, cycle.double_support))
        if found is not None:
            return found
    waiting = _waiting_seed(cycle, plain)
    return None if waiting is None else saddle_region(section_map, fate, [(waiting[0][list(free)], waiting[1])])


def _waiting_seed(cycle: CycleAtPOI, limits: EvaluationLimits) -> tuple[np.ndarray, bool] | None:
    """(role-state deviation, flag) where the trajectory just inside the edge on the +velocity ray comes
    closest to a 2-cycle; None when the ray has no edge within 64 rad/s or the trajectory does not wait."""
    from .search import binary_edge_search

    bracket = binary_edge_search(
        lambda v: evaluate_offset(cycle, 0.0, v, limits).stable, 1e-2, EDGE_BRACKET, max_step=64.0
    )
    if bracket is None:
        return None
    start = perturbed_state(cycle.state, cycle.params, cycle.stance, cycle.poi, 0.0, bracket.stable)
    return seed_from_crossings(_section_crossings(cycle, start, WAIT_STEPS, limits))


def _free_section_map(cycle: CycleAtPOI, free: tuple[int, ...], limits: EvaluationLimits):
    """The step map on the section's free coordinates (:data:`walker_analysis.stability.basin.saddle.SectionMap`):
    (d, steps, rtol or None for ``limits.rtol``, double-support flag of d) -> [(deviation, flag)] at the next
    ``steps`` crossings."""

    def section_map(
        d: np.ndarray, steps: int, rtol: float | None, double_support: bool
    ) -> list[tuple[np.ndarray, bool]]:
        lim = limits if rtol is None else dataclasses.replace(limits, rtol=rtol)
        start = _state_from_role(cycle, _role_from_free(free, d))
        return [(dev[list(free)], flag) for dev, flag in _section_crossings(cycle, start, steps, lim, double_support)]

    return section_map


def _role_from_free(free: tuple[int, ...], d_free: np.ndarray) -> np.ndarray:
    d = np.zeros(9)
    d[list(free)] = np.real(d_free)
    return d


def section_deviation(cycle: CycleAtPOI, row: np.ndarray, stance: int) -> np.ndarray:
    """Role-state deviation (y, th_sw, th_st, xd, yd, om_sw, om_st, z_sw, z_st) of a section crossing (a
    SAMPLE_COLUMNS row with stance leg ``stance``) from the cycle's state there, compared per swing leg."""
    ref = cycle.section_states.get(1 - stance, next(iter(cycle.section_states.values())))
    return _role_state(row, stance) - ref


def _judge_crossing(
    cycle: CycleAtPOI, limits: EvaluationLimits, row: np.ndarray, stance: int, steps: int
) -> tuple[Outcome | None, float]:
    """The verdict at the ``steps``-th section crossing (SAMPLE_COLUMNS row), or None to go on; and the distance."""
    deviation = section_deviation(cycle, row, stance)
    distance = float(np.abs(deviation).max())
    if distance <= limits.tolerance:
        return Outcome("stable", steps, distance), distance
    region = cycle.contraction if limits.early_decision else None
    if region is not None:
        coordinates = region.coordinates(deviation)
        more = region.steps_to_tolerance(deviation, limits.tolerance, limits.max_steps - steps, coordinates)
        if steps + more <= limits.max_steps and (row[_T] + more * cycle.step_period) < limits.sim_time:
            return Outcome(
                "stable",
                steps,
                distance,
                f"inside the contraction region: within {limits.tolerance:g} by step {steps + more} at the latest",
            ), distance
        if steps < limits.max_steps and region.cannot_converge(
            deviation, limits.tolerance, limits.max_steps - steps, coordinates
        ):
            return Outcome(
                "not_converged",
                steps,
                distance,
                f"inside the contraction region but the slowest mode (|mu| {region.rho:.3f}) cannot reach "
                f"{limits.tolerance:g} by step {limits.max_steps}",
            ), distance
    saddle = cycle.saddle if region is not None else None
    if saddle is not None and region is not None:  # (a saddle only with its region)
        d = deviation[list(region.free)]
        flag = _flag(row)
        side = saddle.verdict(d, flag)
        if side is False:
            return Outcome(
                "fell",
                steps,
                distance,
                f"cannot recover: beyond the period-2 saddle's stable manifold (the basin's edge) at step {steps}",
            ), distance
        if side is True:
            more = saddle.steps_to_leave(d, flag) + saddle.branch_steps
            if steps + more <= limits.max_steps and (row[_T] + more * cycle.step_period) < limits.sim_time:
                return Outcome(
                    "stable",
                    steps,
                    distance,
                    f"on the gait's side of the period-2 saddle's stable manifold at step {steps}",
                ), distance
    if steps >= limits.max_steps:
        return Outcome(
            "not_converged", steps, distance, f"still {distance:.2e} from the cycle after {steps} steps"
        ), distance
    return None, distance


def _wall_time(limits: EvaluationLimits, steps: int, distance: float) -> Outcome:
    return Outcome("wall_time", steps, distance, f"wall-time limit {limits.wall_time:g} s reached")


def _stopped(
    cycle: CycleAtPOI,
    sim: Simulator,
    limits: EvaluationLimits,
    steps: int,
    distance: float,
    last_cross_t: float,
    wall0: float,
) -> Outcome | None:
    """The unstable verdict when the simulation cannot go on to another crossing (both methods), else None:
    a fall, no crossing for ``no_crossing_steps`` periods, the simulated- or the wall-time limit."""
    t = sim.time
    if sim.fell is not None:
        return Outcome("fell", steps, distance, f"fell at step {steps}: {sim.fell}")
    if t - last_cross_t >= limits.no_crossing_steps * cycle.step_period - 1e-12:
        return Outcome(
            "no_crossing",
            steps,
            distance,
            f"the section was not crossed for {t - last_cross_t:.2f} s (after step {steps})",
        )
    if t >= limits.sim_time:
        return Outcome("sim_time", steps, distance, f"simulated-time limit {limits.sim_time:g} s reached")
    if time.perf_counter() - wall0 > limits.wall_time:
        return _wall_time(limits, steps, distance)
    return None


def evaluate_offset(
    cycle: CycleAtPOI, angle_offset: float, velocity_offset: float, limits: EvaluationLimits = EvaluationLimits()
) -> Outcome:
    """Simulate from the cycle's POI state with the leg offset by (rad, rad/s) and judge it on the section."""
    start = perturbed_state(cycle.state, cycle.params, cycle.stance, cycle.poi, angle_offset, velocity_offset)
    return evaluate_state(cycle, start, limits)


def evaluate_state(
    cycle: CycleAtPOI,
    start: np.ndarray,
    limits: EvaluationLimits = EvaluationLimits(),
    double_support: bool | None = None,
) -> Outcome:
    """Simulate from ``start`` (a state on the POI's section, with the cycle's stance leg and ``double_support``
    or the cycle's flag) and judge it there."""
    wall0 = time.perf_counter()
    try:
        sim = Simulator(
            cycle.params, "hunt_crossley", start, initial_support=_support(cycle, double_support), rtol=limits.rtol
        )
    except ValueError as exc:
        return Outcome("fell", 0, math.nan, f"bad initial state: {exc}")
    if limits.method == "sampled":
        return _evaluate_sampled(cycle, sim, limits, wall0)
    steps, distance, last_cross_t = 0, math.nan, 0.0
    no_crossing = limits.no_crossing_steps * cycle.step_period
    while True:
        row = sim.next_section_crossing(cycle.poi.event, min(last_cross_t + no_crossing, limits.sim_time))
        if row is not None:
            if row[_T] <= last_cross_t + 1e-9:  # on the section at the start: not a step
                continue
            last_cross_t = float(row[_T])
            steps += 1
            verdict, distance = _judge_crossing(cycle, limits, row, int(row[_STANCE]), steps)
            if verdict is not None:
                return verdict
            if time.perf_counter() - wall0 > limits.wall_time:
                return _wall_time(limits, steps, distance)
            continue
        verdict = _stopped(cycle, sim, limits, steps, distance, last_cross_t, wall0)
        if verdict is not None:
            return verdict


def _evaluate_sampled(cycle: CycleAtPOI, sim: Simulator, limits: EvaluationLimits, wall0: float) -> Outcome:
    """The reference evaluation: sampled every sample_dt in chunks of half a period, crossings from the samples
    (:func:`find_crossings`)."""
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
            verdict, distance = _judge_crossing(cycle, limits, c.row, c.stance, steps)
            if verdict is not None:
                return verdict
        t = sim.time
        verdict = _stopped(cycle, sim, limits, steps, distance, last_cross_t, wall0)
        if verdict is not None:
            return verdict


@dataclass
class SectionOracle:
    """``stable(point)`` for :func:`walker_analysis.stability.basin.find_edge`: point = (leg angle [rad],
    leg angular velocity [rad/s]) in absolute terms; the centre is the cycle's own (angle, velocity)."""

    cycle: CycleAtPOI
    limits: EvaluationLimits = EvaluationLimits()
    outcomes: Counter = field(default_factory=Counter)

    def __post_init__(self) -> None:
        if self.limits.early_decision and self.cycle.contraction is None:
            self.cycle.contraction = contraction_region(self.cycle, self.limits)
        if self.limits.early_decision and self.cycle.saddle is None:
            self.cycle.saddle = saddle_at_cycle(self.cycle, self.limits)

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


def gait_state(
    target: WalkerParams,
    start: WalkerParams | None = None,
    start_state: np.ndarray | None = None,
    start_support: tuple[int, bool] | None = None,
    *,
    settle_steps: int = 30,
    stages: int = 8,
    cache: C.GaitCache | None = None,
) -> tuple[np.ndarray, tuple[int, bool]]:
    """A heel-strike state on ``target``'s gait (as Simulator.handoff gives it).

    The target itself (no ``start``, or an equal one): walked from ``start_state`` (default: its own initial
    condition, else Table 5.1's (5.1)) for ``settle_steps``. A ``start`` differing in one parameter (a CoM
    position of Table 5.6): the limit cycle by Newton continuation in that parameter
    (:func:`.continuation.gait_by_continuation`) from the nearest gait in ``cache``, else
    from ``start``'s gait walked as above; the returned state is the cycle's fixed point on the heel-strike
    section, support (leg 1, double). Only if that fails, continuation (5.2) by walking in ``stages`` stages.
    Raises POIError (with every reason) when no gait is reached. With a ``cache`` shared between calls the
    result depends on the gaits found before (to ~1e-12, enough to move verdicts at a basin's edge); None (an
    empty cache) makes it depend on the arguments only.
    """
    from walker_sim.continuation import continue_gait

    from ..continuation import follow as C

    if cache is None:
        cache = C.GaitCache()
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
        if cache.nearest(target, name) is None:
            state, support = _settled(base, start_state, start_support, settle_steps)
        try:
            cycle = C.gait_by_continuation(target, base, state, support, cache=cache)
            return cycle.fixed_point.copy(), (0, True)
        except C.GaitNotFound as exc:
            reasons.append(f"Newton continuation: {exc}")
    if state is None:
        state, support = _settled(base, start_state, start_support, settle_steps)
    result = continue_gait(
        base, target, initial_state=state, initial_support=support, stages=stages, steps_per_stage=settle_steps
    )
    if result.fell is not None or result.support is None:
        reasons.append(f"walking in {stages} stages: {result.fell}")
        raise POIError(
            f"no gait at {target.name} (b = {target.com_distance:g} m) by continuation from "
            f"b = {base.com_distance:g} m: " + "; ".join(reasons)
        )
    return result.state, result.support


def _settled(
    base: WalkerParams,
    start_state: Sequence[float] | np.ndarray | None,
    start_support: tuple[int, bool] | None,
    settle_steps: int,
) -> tuple[np.ndarray, tuple[int, bool]]:
    from walker_sim.params import load_params

    from ..seed import SeedError, seed_from_params, settle

    if start_state is None:
        start_state = (
            base.initial_state_hunt_crossley
            if base.initial_state_hunt_crossley is not None
            else load_params("table5_1").initial_state_hunt_crossley
        )
    try:
        seed = settle(seed_from_params(base, state=start_state, support=start_support), steps=settle_steps)
    except SeedError as exc:
        raise POIError(str(exc)) from exc
    assert seed.support is not None
    return seed.state, seed.support
