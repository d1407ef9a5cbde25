"""Names the command lines offer as choices, importable without the physics core (numba, scipy).

:mod:`walker_sim.simulation` and :mod:`walker_sim.impact_model` take them from here, so ``--help`` of
``walker``, ``walker-stability`` and ``walker-postprocess`` lists them without compiling anything.
"""

from __future__ import annotations

#: walker models of :func:`walker_sim.simulation.simulate`: the proposed Hunt-Crossley/LuGre model
#: (thesis ch. 2) and the rigid impact model (thesis 2.1, (5.2))
MODELS = ("hunt_crossley", "impact")

#: impact maps of the impact model; ``thesis`` is the default (docs/physics.md says what each one is)
IMPACT_VARIANTS = ("thesis", "derived", "printed")
