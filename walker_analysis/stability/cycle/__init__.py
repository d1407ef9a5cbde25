"""The periodic gait: Newton shooting on the heel-strike Poincare map and its Floquet multipliers (thesis
4.1, 5.5): ``limit_cycle`` for the Hunt-Crossley model, ``impact_cycle`` for the impact model.
"""
