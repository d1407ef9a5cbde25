"""Where a simulated trial starts when no initial state is given: on the parameter set's own gait.

The thesis gives an initial condition for one walker only, (5.1)/(5.2) of Table 5.1 (= trial L#4). Every other
walker -- the trials L#1-L#6 (whose parameter files carry (5.1) with ``initial_state_from: table5_1``), the
Table 5.5 and 5.7 walkers and the measured HM2L -- starts from a heel strike on its own limit cycle, found
the thesis's way (5.2): parameter continuation from the Table 5.1 gait
(:func:`walker_analysis.stability.momentum.angular.walk_onto_gait`, adaptive stages, the state rescaled to the leg
length, then 30 steps settled on the target). It takes well under a second; a caller that starts trials
again (the sim node's resets) passes a ``cache`` dict.

A parameter set whose own initial state is given (``initial_state_from`` empty) and that is not overridden
starts from that state. The impact model always starts from the parameter set's state (5.2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from walker_sim.params import ParameterError, WalkerParams, load_params

from .momentum.angular import GaitNotReached, walk_onto_gait


@dataclass(frozen=True)
class TrialStart:
    state: np.ndarray                        # (10,) or (4,) initial state
    support: tuple[int, bool] | None         # (stance leg, double support) of the proposed model; None: default
    source: str                              # where the state comes from, for the log and the trial metadata



def trial_start(params: WalkerParams, model: str = "hunt_crossley", overridden: bool = False,
                cache: dict[tuple, TrialStart] | None = None) -> TrialStart:
    """The initial state of a trial of ``params`` (see the module docstring); ``overridden``: some of its numbers
    were changed from the parameter file's (its initial state no longer belongs to it). Raises ParameterError
    when the walker has no state to start from or no gait to walk onto."""
    own = params.initial_state(model)
    if model != "hunt_crossley":
        if own is None:
            raise ParameterError("initial_state", f"parameter set {params.name!r} has no initial state for the "
                                                  f"{model} model; give one")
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
        raise ParameterError("params", f"no walking gait of {params.name!r} could be reached from "
                                       f"{(start.name if start else 'table5_1')}: {exc}; give an "
                                       "initial_state") from exc
    found = TrialStart(np.array(gait.state, dtype=float), tuple(gait.support),
                       f"a heel strike on the gait of {params.name}, reached by continuation from "
                       f"{start.name if start else 'table5_1'} (5.2) in {gait.stages} stages and settled for 30 steps")
    if cache is not None:
        cache[key] = found
    return found
