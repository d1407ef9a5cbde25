"""Whole-walker angular momentum and ground-reaction torque about the centre of mass over a step (thesis
5.6): ``angular``.
"""
