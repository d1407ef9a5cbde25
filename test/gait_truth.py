"""Simulated sensor trials, and comparing measured steps with the simulator's ground truth within the live
node's accuracy (a helpers module shared by the gait tests; no tests here).

The accuracy of walker_analysis's live step estimation, measured on simulated trials with noise
(docs/physics.md): heel strike 0.63 ms, step period 0.06 %, step length 0.13 %, hip velocity 0.87 %.
"""

import numpy as np
import pytest

from walker_sim.sensors import SensorConfig, SensorModel
from walker_sim.simulation import simulate

STRIKE_TOL, PERIOD_TOL, LENGTH_TOL, VELOCITY_TOL = 0.63e-3, 0.0006, 0.0013, 0.0087


def match_steps_to_truth(measured, truth):
    """Index into ``truth`` of the true step nearest each measured one; asserts each within the accuracy
    and that no true step is matched twice."""
    times = np.array([s.heel_strike_time for s in truth])
    matched = []
    for e in measured:
        k = int(np.argmin(np.abs(times - e.heel_strike_time)))
        g = truth[k]
        assert abs(e.heel_strike_time - g.heel_strike_time) <= STRIKE_TOL
        assert e.step_period == pytest.approx(g.step_period, rel=PERIOD_TOL)
        assert e.step_length == pytest.approx(g.step_length, rel=LENGTH_TOL)
        assert e.hip_velocity == pytest.approx(g.hip_velocity, rel=VELOCITY_TOL)
        assert e.stance_leg == g.stance_leg
        matched.append(k)
    assert len(set(matched)) == len(matched)  # no true step used twice
    return matched


def sensor_trial(params, model, duration, seed=0, t_offset=0.0, sample_rate=1000):
    """A simulated trial read by the sensors at ``sample_rate``: (result, times s, encoder angles (n, 2) rad,
    specific force (n, 3) m/s^2), times shifted by ``t_offset``."""
    r = simulate(params, model, duration, sample_rate=sample_rate)
    out = SensorModel(SensorConfig(seed=seed), params.ramp_angle, params.gravity, 1.0 / sample_rate).read(r.samples)
    return r, r.samples[:, 0] + t_offset, out["encoder_angles"], out["specific_force"]
