"""Where a stability study starts: walker parameters, model and a state on (or near) the gait.

A study is seeded either from a recorded trial (the bag's trial metadata: ``walker_params``, and for
simulated trials ``simulation.model`` / ``simulation.initial_state``) or from a parameter set + an
optional initial condition. The seed's state is the one the study starts its search from (Newton
shooting, Benettin, the basin's centre); :func:`settle` walks it onto the gait first when asked.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from walker_sim.names import model_spec
from walker_sim.params import ParameterError, WalkerParams, check_model_state, load_params, params_from_mapping
from walker_sim.simulation import MODELS, Simulator

from .errors import WalkerStabilityError


class SeedError(WalkerStabilityError, ValueError):
    """A study cannot be seeded (trial metadata missing or inconsistent, bad state); says what and where."""


@dataclass(frozen=True)
class StudySeed:
    params: WalkerParams
    model: str  # "hunt_crossley" | "impact"
    state: np.ndarray  # (10,) proposed model (ramp frame, SI) or (4,) impact model
    support: tuple[int, bool] | None = None  # (stance leg 0/1, double support) for the proposed model
    label: str = ""  # trial label or parameter-set name, for reports
    origin: str = ""  # where the seed came from (bag path, parameter file)
    notes: tuple[str, ...] = field(default=())

    def describe(self) -> str:
        return f"{self.label or self.params.name} ({self.model}) from {self.origin}"


def _default_state(params: WalkerParams, model: str) -> np.ndarray:
    state = params.initial_state(model)
    if state is None:
        raise SeedError(
            f"parameter set {params.name!r} has no initial condition for the {model} model: give one (--initial-state)"
        )
    return np.array(state, dtype=float)


def seed_from_params(
    params: WalkerParams | str | Path,
    model: str = "hunt_crossley",
    state: Sequence[float] | np.ndarray | None = None,
    support: tuple[int, bool] | None = None,
) -> StudySeed:
    """A seed from a parameter set (bundled name, YAML path or WalkerParams) and an optional state."""
    if model not in MODELS:
        raise SeedError(f"model must be one of {', '.join(MODELS)}, got {model!r}")
    origin = str(params) if not isinstance(params, WalkerParams) else f"parameter set {params.name}"
    try:
        p = params if isinstance(params, WalkerParams) else load_params(params)
        x = _default_state(p, model) if state is None or len(state) == 0 else check_model_state(state, model, "state")
    except (ParameterError, FileNotFoundError) as exc:
        raise SeedError(f"{origin}: {exc}") from exc
    return StudySeed(p, model, np.asarray(x, dtype=float), support, p.label or p.name, origin)


def seed_from_bag(path: str | Path, model: str | None = None) -> StudySeed:
    """A seed from a trial bag's metadata (walker parameters; model and initial state of a simulated trial).

    A rig trial has no model state: its parameter set's thesis initial condition is used, noted in ``notes``.
    """
    from walker_daq.bags.reader import BagError, open_bag

    try:
        with open_bag(path) as reader:
            meta = reader.trial_metadata()
    except BagError as exc:
        raise SeedError(str(exc)) from exc
    if meta is None:
        raise SeedError(
            f"{path}: the bag has no trial metadata (walker/trial_metadata or metadata.yaml "
            f"custom_data walker_trial): give the parameters directly (--params)"
        )
    if not meta.walker_params:
        raise SeedError(f"{path}: trial metadata has no walker_params")
    try:
        params = params_from_mapping(_mapping_without_extras(meta.walker_params), meta.params_name or "trial")
    except ParameterError as exc:
        raise SeedError(f"{path}: trial metadata walker_params: {exc}") from exc
    sim: dict[str, Any] = dict(meta.simulation or {})
    chosen = model or sim.get("model") or "hunt_crossley"
    if chosen not in MODELS:
        raise SeedError(f"{path}: model {chosen!r} is not one of {', '.join(MODELS)}")
    notes: list[str] = []
    state = sim.get("initial_state") if sim.get("model", chosen) == chosen else None
    if state is not None and len(state) != model_spec(chosen).state_size:
        raise SeedError(
            f"{path}: trial metadata simulation.initial_state has {len(state)} values, "
            f"the {chosen} model needs {model_spec(chosen).state_size}"
        )
    if state is None:
        notes.append("no simulated initial state in the trial: started from the parameter set's initial condition")
        state = _default_state(params, chosen)
    ramp = meta.ramp_angle
    if ramp is not None and not math.isclose(float(ramp), params.ramp_angle, rel_tol=1e-9, abs_tol=1e-12):
        raise SeedError(
            f"{path}: trial metadata ramp_angle {ramp} rad disagrees with walker_params "
            f"ramp_angle {params.ramp_angle} rad"
        )
    support = sim.get("initial_support") if sim.get("model", chosen) == chosen else None
    return StudySeed(
        params,
        chosen,
        np.array(state, dtype=float),
        (int(support[0]), bool(support[1])) if support else None,
        meta.trial_label or params.name,
        str(path),
        tuple(notes),
    )


def _mapping_without_extras(walker_params: dict[str, Any]) -> dict[str, Any]:
    # WalkerParams.to_dict() also carries name/label; params_from_mapping takes the name separately
    return {k: v for k, v in walker_params.items() if k not in ("name",)}


def settle(seed: StudySeed, steps: int = 20, time_limit: float = 60.0) -> StudySeed:
    """Walk ``steps`` steps from the seed and return a seed at the last heel strike (on the gait).

    Raises SeedError (with the step count) if the walker falls or no step happens.
    """
    sim = Simulator(seed.params, seed.model, seed.state, initial_support=seed.support)
    t = 0.0
    while len(sim.steps) < steps and sim.fell is None and t < time_limit:
        t += 2.0
        sim.advance(t)
    if sim.fell is not None:
        raise SeedError(f"{seed.describe()}: fell at step {len(sim.steps)} while settling onto the gait: {sim.fell}")
    if len(sim.steps) < steps:
        raise SeedError(f"{seed.describe()}: only {len(sim.steps)} steps in {time_limit:g} s of settling")
    state, support = sim.handoff()
    return StudySeed(
        seed.params, seed.model, state, support, seed.label, seed.origin, seed.notes + (f"settled for {steps} steps",)
    )
