"""Natural-parameter continuation of a gait, the procedure of thesis 5.2 done by program: move parameters
from one set to another in small stages, each stage starting from a state on the previous stage's gait.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .params import ARRAY_FIELDS, WalkerParams
from .simulation import Simulator


@dataclass
class ContinuationResult:
    params: WalkerParams                  # the last parameter set reached
    state: np.ndarray                     # a state on its gait (see Simulator.handoff)
    support: tuple[int, bool] | None
    stages_done: int
    fell: str | None                      # None when the target was reached walking
    simulator: Simulator | None = None    # the last stage's simulator (its steps are on the target gait)


def interpolate_params(start: WalkerParams, end: WalkerParams, fraction: float) -> WalkerParams:
    """Parameters a fraction of the way from ``start`` to ``end`` (all numeric model fields, linearly)."""
    changes = {f: getattr(start, f) + fraction * (getattr(end, f) - getattr(start, f)) for f in ARRAY_FIELDS}
    changes["name"] = end.name if fraction >= 1.0 else f"{start.name}->{end.name}@{fraction:.3f}"
    return dataclasses.replace(start, **changes)


def continue_gait(start: WalkerParams, end: WalkerParams, model: str = "hunt_crossley", *,
                  initial_state: np.ndarray | None = None, initial_support: tuple[int, bool] | None = None,
                  stages: int = 4, steps_per_stage: int = 20, impact_variant: str = "thesis") -> ContinuationResult:
    """Walk ``steps_per_stage`` steps at each of ``stages`` parameter sets between ``start`` and ``end``.

    Stage 0 runs ``start`` itself from ``initial_state`` (default: its thesis initial condition).
    """
    state, support = initial_state, initial_support
    params = start
    sim = None
    for stage in range(stages + 1):
        params = start if stage == 0 else interpolate_params(start, end, stage / stages)
        sim = Simulator(params, model, state, impact_variant=impact_variant, initial_support=support)
        t = 0.0
        while len(sim.steps) < steps_per_stage and sim.fell is None:
            t += 2.0
            sim.advance(t)
        if sim.fell is not None:
            return ContinuationResult(params, sim.current_sample()[1:11] if model != "impact" else sim.initial_state,
                                      None, stage, f"stage {stage}/{stages}: {sim.fell}", sim)
        state, support = sim.handoff()
    return ContinuationResult(params, state, support, stages, None, sim)
