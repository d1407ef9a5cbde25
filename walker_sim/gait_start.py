"""Where a simulated trial starts when no initial state is given: on the parameter set's own gait.

The thesis gives an initial condition for one walker only, (5.1)/(5.2) of Table 5.1 (= trial L#4). Every other
walker -- the trials L#1-L#6 (whose parameter files carry (5.1) with ``initial_state_from: table5_1``), the
Table 5.5 and 5.7 walkers and the measured HM2L -- starts from a heel strike on its own limit cycle, found
the thesis's way (5.2): parameter continuation from the Table 5.1 gait
(:func:`walk_onto_gait`, adaptive stages, the state rescaled to the leg length, then 30 steps settled on the
target). It takes well under a second; a caller that starts trials
again (the sim node's resets) passes a ``cache`` dict.

A parameter set whose own initial state is given (``initial_state_from`` empty) and that is not overridden
starts from that state. The impact model always starts from the parameter set's state (5.2).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from . import hunt_crossley as hc
from .continuation import interpolate_params
from .errors import WalkerSimError
from .params import ParameterError, WalkerParams, load_params
from .simulation import Simulator


class GaitNotReached(WalkerSimError, RuntimeError):
    """The continuation onto a walker's gait failed (the walker fell at the smallest stage)."""


def rescale_state(state: np.ndarray, old: WalkerParams, new: WalkerParams, stance: int) -> np.ndarray:
    """Carry a heel-strike state to a walker of another size: same angles and stance-foot penetration,
    velocities scaled by sqrt(l_new/l_old) (Froude similarity), angular rates by its inverse."""
    q = np.array(state, dtype=float)
    th = q[2 + stance]
    depth_old = hc.foot_geometry(old.as_array(), th)[1]  # c_y of (2.14)
    depth_new = hc.foot_geometry(new.as_array(), th)[1]
    q[1] += depth_new - depth_old
    s = math.sqrt(new.leg_length / old.leg_length)
    q[4:6] *= s
    q[6:8] /= s
    return q


def walk(
    params: WalkerParams, state: np.ndarray, support: tuple[int, bool] | None, steps: int, time_limit: float
) -> Simulator:
    """``params`` walked from ``state`` until ``steps`` steps, a fall or ``time_limit`` s of sim time."""
    sim = Simulator(params, "hunt_crossley", state, initial_support=support)
    t = 0.0
    while len(sim.steps) < steps and sim.fell is None and t < time_limit:
        t += 2.0
        sim.advance(t)
    return sim


def _handoff(sim: Simulator) -> tuple[np.ndarray, tuple[int, bool]]:
    """``sim.handoff()`` of a proposed-model walk (:func:`walk`), which always has its support mode."""
    q, sup = sim.handoff()
    assert sup is not None  # only the impact model hands off without one
    return q, sup


@dataclass(frozen=True)
class GaitState:
    params: WalkerParams
    state: np.ndarray  # the state at a heel strike on the gait (Simulator.handoff)
    support: tuple[int, bool]
    stages: int  # continuation stages walked
    step_change: float  # relative step-to-step change of the period at the end


def walk_onto_gait(
    target: WalkerParams,
    start: WalkerParams | None = None,
    state: np.ndarray | None = None,
    support: tuple[int, bool] | None = None,
    *,
    steps_per_stage: int = 10,
    settle_steps: int = 30,
    first_fraction: float = 0.25,
    min_fraction: float = 1.0 / 512,
    wall_time_limit: float = 120.0,
) -> GaitState:
    """A heel-strike state on ``target``'s gait, by continuation (5.2) from ``start`` (default: Table 5.1 from
    (5.1)). Each stage moves the parameters a fraction of the way (halved after a fall, grown by 1.5 after a
    success) and rescales the state (:func:`rescale_state`). Raises GaitNotReached with the fraction reached.
    """
    deadline = time.monotonic() + wall_time_limit
    start = start or load_params("table5_1")
    sim = walk(
        start,
        state if state is not None else np.array(start.initial_state_hunt_crossley),
        support,
        steps_per_stage,
        60.0,
    )
    if sim.fell is not None:
        raise GaitNotReached(f"{start.name}: the start walker does not walk: {sim.fell}")
    q, sup = _handoff(sim)
    current, fraction, step, stages = start, 0.0, first_fraction, 0
    while fraction < 1.0:
        if time.monotonic() > deadline:
            raise GaitNotReached(f"wall-time limit {wall_time_limit:g} s at fraction {fraction:.4f} to {target.name}")
        trial_fraction = min(1.0, fraction + step)
        trial = interpolate_params(start, target, trial_fraction)
        if trial_fraction >= 1.0:
            trial = target
        sim = walk(trial, rescale_state(q, current, trial, sup[0]), sup, steps_per_stage, 60.0)
        stages += 1
        if sim.fell is None and len(sim.steps) >= steps_per_stage:
            q, sup = _handoff(sim)
            current, fraction, step = trial, trial_fraction, step * 1.5
        else:
            step /= 2.0
            if step < min_fraction:
                raise GaitNotReached(
                    f"continuation {start.name} -> {target.name} stuck at fraction "
                    f"{fraction:.4f}: {sim.fell or 'too few steps'}"
                )
    sim = walk(target, q, sup, settle_steps, max(120.0, 3.0 * settle_steps))
    if sim.fell is not None or len(sim.steps) < settle_steps:
        raise GaitNotReached(
            f"{target.name}: fell while settling on the gait: {sim.fell or f'only {len(sim.steps)} steps'}"
        )
    periods = [s.step_period for s in sim.steps[-3:]]
    q, sup = _handoff(sim)
    return GaitState(target, q, sup, stages, abs(periods[-1] - periods[-2]) / periods[-1])


@dataclass(frozen=True)
class TrialStart:
    state: np.ndarray  # (10,) or (4,) initial state
    support: tuple[int, bool] | None  # (stance leg, double support) of the proposed model; None: default
    source: str  # where the state comes from, for the log and the trial metadata


def trial_start(
    params: WalkerParams,
    model: str = "hunt_crossley",
    overridden: bool = False,
    cache: dict[tuple, TrialStart] | None = None,
) -> TrialStart:
    """The initial state of a trial of ``params`` (see the module docstring); ``overridden``: some of its numbers
    were changed from the parameter file's (its initial state no longer belongs to it). Raises ParameterError
    when the walker has no state to start from or no gait to walk onto."""
    own = params.initial_state(model)
    if model != "hunt_crossley":
        if own is None:
            raise ParameterError(
                "initial_state", f"parameter set {params.name!r} has no initial state for the {model} model; give one"
            )
        return TrialStart(np.array(own, dtype=float), None, f"the initial state of parameter set {params.name}")
    if own is not None and not params.initial_state_from and not overridden:
        return TrialStart(np.array(own, dtype=float), None, f"the initial state of parameter set {params.name}")
    key = (params.name, tuple(params.as_array().tolist()), params.initial_state_from)
    if cache is not None and key in cache:
        return cache[key]
    start = load_params(params.initial_state_from) if params.initial_state_from else None
    try:
        gait = walk_onto_gait(params, start)
    except GaitNotReached as exc:
        raise ParameterError(
            "params",
            f"no walking gait of {params.name!r} could be reached from "
            f"{(start.name if start else 'table5_1')}: {exc}; give an "
            "initial_state",
        ) from exc
    found = TrialStart(
        np.array(gait.state, dtype=float),
        gait.support,
        f"a heel strike on the gait of {params.name}, reached by continuation from "
        f"{start.name if start else 'table5_1'} (5.2) in {gait.stages} stages and settled for 30 steps",
    )
    if cache is not None:
        cache[key] = found
    return found
