"""Whole-walker angular momentum and ground-reaction torque about the centre of mass over a step (thesis 5.6).

The proposed (Hunt-Crossley) model, ramp frame (x down the ramp, y along the ramp normal, z out of the
sagittal plane: counter-clockwise positive, the sense of a growing leg angle). Bodies: the hip point mass M at
(x, y) and two legs of mass m with their CoM at (x + b sin th, y - b cos th) and inertia m r_g^2 (2.3)-(2.6).

* H_com = sum_i m_i (r_i - r_c) x (v_i - v_c) + m r_g^2 (th1' + th2'), kg m^2/s
* tau_com = sum_feet (p_k - r_c) x F_k, N m, with the contact forces (N_k along y, friction F_k along x) at the
  contact points p_k = hip + (c_x, -c_y) (2.14). Gravity is uniform, so it has no moment about the CoM and
  dH_com/dt = tau_com exactly (checked in test_momentum.py).
* Mean absolute value over a step (5.4): (1/T) int_0^T |f(t)| dt; normalised (5.6.1): H / (l (2m+M) v_hip),
  tau / (l (2m+M) g), v_hip the step's average hip velocity.

A walker without a thesis initial condition (Tables 5.5-5.7) is walked onto its gait from the Table 5.1 gait by
:func:`walker_sim.gait_start.walk_onto_gait`: parameter continuation (5.2) with adaptive stages and the state
rescaled to the leg length.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from walker_sim import hunt_crossley as hc
from walker_sim.gait_start import GaitNotReached, GaitState, walk, walk_onto_gait
from walker_sim.params import WalkerParams, load_params, params_from_mapping
from walker_sim.simulation import Simulator

from ..runner import Task

if TYPE_CHECKING:
    from ..continuation import follow as C


# ---------------------------------------------------------------------------------------------------------
# kinematics and the two quantities (pure, vectorised over sample rows)


def _states(samples: np.ndarray) -> np.ndarray:
    """Q (n, 10) from SAMPLE_COLUMNS rows (n, 13) or states (n, 10)."""
    s = np.atleast_2d(np.asarray(samples, dtype=float))
    return s[:, 1:11] if s.shape[1] == 13 else s


def body_positions_velocities(Q: np.ndarray, params: WalkerParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions and velocities (n, 3, 2) of hip, leg 1 CoM, leg 2 CoM [m, m/s] and their masses (3,) [kg]."""
    b = params.com_distance
    x, y, th1, th2, xd, yd, w1, w2 = (Q[:, i] for i in range(8))
    pos = np.stack(
        [
            np.stack([x, y], -1),
            np.stack([x + b * np.sin(th1), y - b * np.cos(th1)], -1),
            np.stack([x + b * np.sin(th2), y - b * np.cos(th2)], -1),
        ],
        axis=1,
    )
    vel = np.stack(
        [
            np.stack([xd, yd], -1),
            np.stack([xd + b * np.cos(th1) * w1, yd + b * np.sin(th1) * w1], -1),
            np.stack([xd + b * np.cos(th2) * w2, yd + b * np.sin(th2) * w2], -1),
        ],
        axis=1,
    )
    masses = np.array([params.hip_mass, params.leg_mass, params.leg_mass])
    return pos, vel, masses


def centre_of_mass(samples: np.ndarray, params: WalkerParams) -> tuple[np.ndarray, np.ndarray]:
    """Whole-walker CoM position [m] and velocity [m/s], each (n, 2), ramp frame."""
    pos, vel, masses = body_positions_velocities(_states(samples), params)
    w = masses / masses.sum()
    return np.einsum("j,njk->nk", w, pos), np.einsum("j,njk->nk", w, vel)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def angular_momentum_about_com(samples: np.ndarray, params: WalkerParams) -> np.ndarray:
    """Whole-walker angular momentum about its CoM (n,), kg m^2/s (5.6.1)."""
    Q = _states(samples)
    pos, vel, masses = body_positions_velocities(Q, params)
    rc, vc = centre_of_mass(Q, params)
    orbital = np.einsum("j,nj->n", masses, _cross(pos - rc[:, None, :], vel - vc[:, None, :]))
    return orbital + params.leg_mass * params.radius_of_gyration**2 * (Q[:, 6] + Q[:, 7])


def contact_forces_of(samples: np.ndarray, params: WalkerParams, smooth: bool = False) -> np.ndarray:
    """(N1, N2, Ff1, Ff2) [N] (n, 4) for SAMPLE_COLUMNS rows, with each row's support state (2.19-2.21)."""
    rows = np.atleast_2d(np.asarray(samples, dtype=float))
    p = params.as_array()
    return np.array([hc.contact_forces(r[1:11], p, int(r[11]), bool(r[12] > 0.5), smooth) for r in rows])


def contact_points(samples: np.ndarray, params: WalkerParams) -> np.ndarray:
    """Contact points of both feet (n, 2, 2) [m], ramp frame: hip + (c_x, -c_y) of (2.14)."""
    Q = _states(samples)
    p = params.as_array()
    pts = []
    for leg in range(2):
        cx, cy = np.array([hc.foot_geometry(p, th) for th in Q[:, 2 + leg]]).reshape(-1, 2).T
        pts.append(np.stack([Q[:, 0] + cx, Q[:, 1] - cy], -1))
    return np.stack(pts, axis=1)


def ground_reaction_torque_about_com(
    samples: np.ndarray, params: WalkerParams, forces: np.ndarray | None = None, smooth: bool = False
) -> np.ndarray:
    """Torque of the ground reactions about the whole-walker CoM (n,), N m (5.6.1)."""
    f = contact_forces_of(samples, params, smooth) if forces is None else np.atleast_2d(forces)
    rc, _ = centre_of_mass(samples, params)
    arm = contact_points(samples, params) - rc[:, None, :]
    force = np.stack([np.stack([f[:, 2], f[:, 0]], -1), np.stack([f[:, 3], f[:, 1]], -1)], axis=1)
    return _cross(arm, force).sum(axis=1)


def angular_momentum_rate_about_com(
    Q: np.ndarray, params: WalkerParams, stance: int, double_support: bool, smooth: bool = False
) -> float:
    """dH_com/dt [N m] from the equations of motion (2.25)-(2.29) at one state (for the invariant check).

    dH_com/dt = sum_i m_i (r_i - r_c) x a_i + m r_g^2 (th1'' + th2'') (the v_c terms cancel).
    """
    Q = np.asarray(Q, dtype=float)
    d = hc.rhs(Q, params.as_array(), int(stance), bool(double_support), smooth)
    b = params.com_distance
    th1, th2 = Q[2], Q[3]
    acc = []
    for th, w, wd in ((th1, Q[6], d[6]), (th2, Q[7], d[7])):
        # leg CoM acceleration: hip + b (cos th th'' - sin th th'^2, sin th th'' + cos th th'^2)
        acc.append(
            (
                d[4] + b * (math.cos(th) * wd - math.sin(th) * w * w),
                d[5] + b * (math.sin(th) * wd + math.cos(th) * w * w),
            )
        )
    pos, _, masses = body_positions_velocities(Q[None, :], params)
    rc, _ = centre_of_mass(Q[None, :], params)
    a = np.array([(d[4], d[5]), acc[0], acc[1]])
    rel = pos[0] - rc[0]
    return float(np.dot(masses, _cross(rel, a)) + params.leg_mass * params.radius_of_gyration**2 * (d[6] + d[7]))


def mean_absolute(t: np.ndarray, f: np.ndarray) -> float:
    """(5.4): (1/T) int |f| dt over the samples' span (trapezoid rule)."""
    span = float(t[-1] - t[0])
    return float(np.trapezoid(np.abs(f), t) / span)


# ---------------------------------------------------------------------------------------------------------
# onto the gait


def onto_gait_from_neighbour(
    target: WalkerParams,
    base: WalkerParams,
    *,
    settle_steps: int = 30,
    wall_time_limit: float = 120.0,
    cache: C.GaitCache | None = None,
) -> tuple[GaitState, str]:
    """A heel-strike state on ``target``'s gait when it differs from ``base`` in one parameter (a CoM position
    of Table 5.6): the limit cycle by Newton continuation from the nearest gait in ``cache`` (None: an empty
    one), else from ``base``'s gait (:func:`walk_onto_gait`), then ``settle_steps`` steps walked on it. Falls back to
    :func:`walk_onto_gait` of the target; raises GaitNotReached with every reason. Returns (state, method).
    """
    from ..continuation import follow as C
    from ..cycle.limit_cycle import nontrivial_multipliers

    if cache is None:
        cache = C.GaitCache()
    try:
        name = C.differing_field(base, target)
        state = support = None
        if cache.nearest(target, name or "com_distance") is None:
            g = walk_onto_gait(base, settle_steps=10, wall_time_limit=wall_time_limit)
            state, support = g.state, g.support
        cycle = C.gait_by_continuation(target, base, state, support, wall_time_limit=wall_time_limit, cache=cache)
    except (C.GaitNotFound, GaitNotReached, ValueError) as exc:
        reason = f"Newton continuation from {base.name}: {exc}"
    else:
        sim = walk(target, cycle.fixed_point, (0, True), settle_steps, max(120.0, 3.0 * settle_steps))
        if sim.fell is None and len(sim.steps) >= settle_steps:
            periods = [s.step_period for s in sim.steps[-3:]]
            q, sup = sim.handoff()
            assert sup is not None  # walk() walks the proposed model, which hands off with its support
            return (
                GaitState(target, q, sup, 0, abs(periods[-1] - periods[-2]) / periods[-1]),
                f"Newton continuation in {name} from the nearest gait found (period {cycle.period:.5f} s, "
                f"max |mu| {float(np.max(np.abs(nontrivial_multipliers(cycle.poincare_multipliers)))):.4f})",
            )
        reason = (
            f"{target.name}: the continued cycle (period {cycle.period:.5f} s) fell while settling: "
            f"{sim.fell or f'only {len(sim.steps)} steps'}"
        )
    try:
        g = walk_onto_gait(target, settle_steps=settle_steps, wall_time_limit=wall_time_limit)
    except GaitNotReached as exc:
        raise GaitNotReached(f"{reason}; walking from table5_1: {exc}") from exc
    return g, f"walked by continuation from table5_1 in {g.stages} stages ({reason})"


# ---------------------------------------------------------------------------------------------------------
# one step


@dataclass(frozen=True)
class StepMomentum:
    """H_com and tau_com sampled over one step (heel strike to heel strike) on the gait."""

    params: WalkerParams
    time: np.ndarray  # s from the first heel strike
    angular_momentum: np.ndarray  # H_com, kg m^2/s
    torque: np.ndarray  # tau_com, N m
    com: np.ndarray  # (n, 2) CoM position, m
    period: float  # step period T, s
    hip_velocity: float  # average hip velocity over the step, m/s

    @property
    def momentum_scale(self) -> float:
        """l (2m+M) v_hip, kg m^2/s: the normalisation of H (5.6)."""
        return self.params.leg_length * self.params.total_mass * self.hip_velocity

    @property
    def torque_scale(self) -> float:
        """l (2m+M) g, N m: the normalisation of tau (5.6)."""
        return self.params.leg_length * self.params.total_mass * self.params.gravity

    def summary(self) -> dict[str, float]:
        """Mean absolute (5.4) and maximum absolute H and tau, raw [SI] and normalised [-]."""
        out = {
            "period_s": self.period,
            "hip_velocity_m_s": self.hip_velocity,
            "com_distance_m": self.params.com_distance,
            "com_fraction": self.params.com_distance / self.params.leg_length,
            "mean_abs_angular_momentum": mean_absolute(self.time, self.angular_momentum),
            "max_abs_angular_momentum": float(np.max(np.abs(self.angular_momentum))),
            "mean_abs_torque": mean_absolute(self.time, self.torque),
            "max_abs_torque": float(np.max(np.abs(self.torque))),
        }
        for name in ("mean_abs_angular_momentum", "max_abs_angular_momentum"):
            out[name + "_norm"] = out[name] / self.momentum_scale
        for name in ("mean_abs_torque", "max_abs_torque"):
            out[name + "_norm"] = out[name] / self.torque_scale
        return out


def step_momentum(gait_state: GaitState, sample_rate: float = 20000.0) -> StepMomentum:
    """Simulate one step from a heel-strike state on the gait and sample H_com, tau_com at ``sample_rate`` Hz."""
    sim = Simulator(gait_state.params, "hunt_crossley", gait_state.state, initial_support=gait_state.support)
    horizon = 3.0
    times = np.arange(0.0, horizon, 1.0 / sample_rate)
    samples: list[np.ndarray] = []
    t = 0.0
    while not sim.heel_strikes and sim.fell is None and t < horizon:
        t_next = t + 0.25
        adv = sim.advance(t_next, times[(times > t - 1e-12) & (times <= t_next)])
        samples.append(adv.samples)
        t = t_next
    if not sim.heel_strikes:
        raise GaitNotReached(f"{gait_state.params.name}: no heel strike within {horizon} s: {sim.fell}")
    strike = sim.heel_strikes[0]
    rows = np.vstack(samples)
    rows = np.vstack([rows[rows[:, 0] < strike.time], strike.sample[None, :]])
    forces = contact_forces_of(rows, gait_state.params)
    rc, _ = centre_of_mass(rows, gait_state.params)
    period = float(strike.time)
    return StepMomentum(
        gait_state.params,
        rows[:, 0].copy(),
        angular_momentum_about_com(rows, gait_state.params),
        ground_reaction_torque_about_com(rows, gait_state.params, forces),
        rc,
        period,
        float((strike.sample[1] - rows[0, 1]) / period),
    )


# ---------------------------------------------------------------------------------------------------------
# the study: one evaluation per walker (e.g. per CoM position of Table 5.6)


def params_from_payload(payload: Mapping[str, Any]) -> WalkerParams:
    """``payload["params"]``: a bundled name / YAML path or a mapping; ``payload["overrides"]``: field changes."""
    spec = payload["params"]
    base = params_from_mapping(spec, spec.get("name", "custom")) if isinstance(spec, Mapping) else load_params(spec)
    overrides = dict(payload.get("overrides") or {})
    return dataclasses.replace(base, **overrides) if overrides else base


def evaluate_momentum(payload: dict) -> dict:
    """Runner evaluation: walk onto the walker's gait, sample one step, return the (5.4) summary and traces.

    payload: params, overrides, sample_rate [Hz], settle_steps, wall_time_limit [s], trace_points (decimation
    of the returned traces for the figures).
    """
    start = time.perf_counter()
    try:
        params = params_from_payload(payload)
    except (KeyError, TypeError, ValueError, FileNotFoundError) as exc:
        return {"outcome": "bad_input", "error": f"{type(exc).__name__}: {exc}"}
    settle_steps = int(payload.get("settle_steps", 30))
    wall_time_limit = float(payload.get("wall_time_limit", 120.0))
    base = params_from_payload({"params": payload["params"]}) if payload.get("overrides") else None
    try:
        if base is not None and not np.array_equal(base.as_array(), params.as_array()):
            gait_state, method = onto_gait_from_neighbour(
                params, base, settle_steps=settle_steps, wall_time_limit=wall_time_limit
            )
        else:
            gait_state = walk_onto_gait(params, settle_steps=settle_steps, wall_time_limit=wall_time_limit)
            method = f"walked by continuation from table5_1 in {gait_state.stages} stages"
    except GaitNotReached as exc:
        return {"outcome": "fell", "error": str(exc), "wall_s": time.perf_counter() - start}
    step = step_momentum(gait_state, float(payload.get("sample_rate", 20000.0)))
    n = int(payload.get("trace_points", 400))
    idx = _trace_indices(step, n)
    return {
        "outcome": "ok",
        **step.summary(),
        "continuation_stages": gait_state.stages,
        "gait_method": method,
        "step_change": gait_state.step_change,
        "wall_s": time.perf_counter() - start,
        "trace": {
            "t": step.time[idx].tolist(),
            "angular_momentum": step.angular_momentum[idx].tolist(),
            "torque": step.torque[idx].tolist(),
        },
    }


def _trace_indices(step: StepMomentum, n: int) -> np.ndarray:
    # an even grid plus the extremes, so decimated traces keep the peaks of the figures
    idx = set(np.linspace(0, step.time.size - 1, max(2, n)).astype(int).tolist())
    idx.add(int(np.argmax(np.abs(step.angular_momentum))))
    idx.add(int(np.argmax(np.abs(step.torque))))
    return np.array(sorted(idx))


def com_sweep_tasks(
    params: str | Mapping[str, Any],
    com_distances: Sequence[float],
    *,
    sample_rate: float = 20000.0,
    settle_steps: int = 30,
    wall_time_limit: float = 120.0,
) -> list[Task]:
    """One task per CoM position b [m] (figures 5.20/5.21: Table 5.5 with Table 5.6's b)."""
    return [
        Task(
            f"b{b:.4f}",
            {
                "params": params,
                "overrides": {"com_distance": float(b)},
                "sample_rate": sample_rate,
                "settle_steps": settle_steps,
                "wall_time_limit": wall_time_limit,
            },
        )
        for b in com_distances
    ]
