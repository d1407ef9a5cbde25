"""Natural-parameter continuation of a gait, the procedure of thesis 5.2 done by program: move parameters
from one set to another in small stages, each stage starting from a state on the previous stage's gait.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .gait import gait_summary
from .params import ARRAY_FIELDS, WalkerParams, load_params
from .simulation import Simulator, simulate


@dataclass
class ContinuationResult:
    params: WalkerParams  # the last parameter set reached
    state: np.ndarray  # a state on its gait (see Simulator.handoff)
    support: tuple[int, bool] | None
    stages_done: int
    fell: str | None  # None when the target was reached walking
    simulator: Simulator | None = None  # the last stage's simulator (its steps are on the target gait)


def interpolate_params(start: WalkerParams, end: WalkerParams, fraction: float) -> WalkerParams:
    """Parameters a fraction of the way from ``start`` to ``end`` (all numeric model fields, linearly)."""
    changes = {f: getattr(start, f) + fraction * (getattr(end, f) - getattr(start, f)) for f in ARRAY_FIELDS}
    changes["name"] = end.name if fraction >= 1.0 else f"{start.name}->{end.name}@{fraction:.3f}"
    return dataclasses.replace(start, **changes)


def continue_gait(
    start: WalkerParams,
    end: WalkerParams,
    model: str = "hunt_crossley",
    *,
    initial_state: np.ndarray | None = None,
    initial_support: tuple[int, bool] | None = None,
    stages: int = 4,
    steps_per_stage: int = 20,
    impact_variant: str = "thesis",
) -> ContinuationResult:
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
            return ContinuationResult(
                params,
                sim.current_sample()[1:11] if model != "impact" else sim.initial_state,
                None,
                stage,
                f"stage {stage}/{stages}: {sim.fell}",
                sim,
            )
        state, support = sim.handoff()
    assert state is not None  # handed off by the last stage (stages >= 0)
    return ContinuationResult(params, state, support, stages, None, sim)


def trial_gaits(
    model: str,
    impact_variant: str = "thesis",
    steps: int = 20,
    stop: Callable[[], bool] | None = None,
    done: Callable[[str], None] | None = None,
) -> dict[str, dict]:
    """Settled gait of each validation trial L#1-L#6, reached by continuation from L#4 (= Table 5.1 with its
    thesis initial condition), as the thesis did by hand (5.2). Returns label -> :func:`walker_sim.gait.gait_summary`;
    ``stop()`` true: the trials done so far; ``done(label)`` after each trial (progress). ``walker trials``."""
    out: dict[str, dict] = {}
    l4 = load_params("trial_L4")
    for chain in (("L4", "L5", "L6"), ("L4", "L3", "L2", "L1")):
        start, state, support = l4, None, None
        for label in chain[1:]:
            if stop is not None and stop():
                return dict(sorted(out.items()))
            target = load_params(f"trial_{label}")
            result = continue_gait(
                start,
                target,
                model,
                initial_state=state,
                initial_support=support,
                stages=8 if label in ("L1", "L6") else 4,
                steps_per_stage=steps,
                impact_variant=impact_variant,
            )
            out[label] = gait_summary(target, result.simulator.steps if result.simulator else [], result.fell)
            if done is not None:
                done(label)
            if result.fell:
                break
            start, state, support = target, result.state, result.support
    if stop is not None and stop():
        return dict(sorted(out.items()))
    direct = simulate(l4, model, steps * 0.6, impact_variant=impact_variant)
    out["L4"] = gait_summary(l4, direct.steps, direct.fell)
    if done is not None:
        done("L4")
    return dict(sorted(out.items()))
