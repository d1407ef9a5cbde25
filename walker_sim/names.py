"""Names the command lines offer as choices, importable without the physics core (numba, scipy).

:mod:`walker_sim.simulation` and :mod:`walker_sim.impact_model` take them from here, so ``--help`` of
``walker``, ``walker-stability`` and ``walker-postprocess`` lists them without compiling anything.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ModelSpec:
    """What the rest of the project needs to know of a walker model without importing its physics."""

    name: str
    state: tuple[str, ...]  # the state's components in order (SI: m, rad, m/s, rad/s)
    initial_state_field: str  # the WalkerParams field holding a parameter set's initial state
    summary: str

    @property
    def state_size(self) -> int:
        return len(self.state)


#: walker models of :func:`walker_sim.simulation.simulate`: the proposed Hunt-Crossley/LuGre model
#: (thesis ch. 2, state of (2.26)) and the rigid impact model (thesis 2.1, (5.2)); the steppers that integrate
#: them are :data:`walker_sim.simulation.STEPPERS`
MODEL_SPECS: dict[str, ModelSpec] = {
    "hunt_crossley": ModelSpec(
        "hunt_crossley",
        ("x", "y", "theta1", "theta2", "x_dot", "y_dot", "theta1_dot", "theta2_dot", "z1", "z2"),
        "initial_state_hunt_crossley",
        "Hunt-Crossley contact + LuGre friction, single and double support (proposed)",
    ),
    "impact": ModelSpec(
        "impact",
        ("theta_stance", "theta_swing", "theta_stance_dot", "theta_swing_dot"),
        "initial_state_impact",
        "rigid impact model (compass gait with arc feet)",
    ),
}
MODELS = tuple(MODEL_SPECS)


def model_spec(model: str) -> ModelSpec:
    """The :class:`ModelSpec` of ``model``; ValueError naming the models if unknown."""
    try:
        return MODEL_SPECS[model]
    except KeyError:
        raise ValueError(f"model must be one of {', '.join(MODELS)}, got {model!r}") from None


#: impact maps of the impact model; ``thesis`` is the default (docs/physics.md says what each one is)
IMPACT_VARIANTS = ("thesis", "derived", "printed")
