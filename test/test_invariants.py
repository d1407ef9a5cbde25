"""Invariants of the proposed model: energy in free flight, leg-swap symmetry, contact forces, no-slip."""

import numpy as np
import pytest

from walker_sim import hunt_crossley as hc
from walker_sim.params import load_params
from walker_sim.simulation import Simulator, simulate


@pytest.mark.slow
def test_energy_is_conserved_in_free_flight():
    p = load_params("table5_1")
    pa = p.as_array()
    q0 = np.array([0.0, 2.0, 0.3, -0.2, 0.4, 0.5, 1.5, -2.0, 1e-6, -1e-6])
    sim = Simulator(p, "hunt_crossley", q0, rtol=1e-9, heel_strike_timeout=10.0)
    adv = sim.advance(0.4, np.linspace(0.0, 0.4, 81))
    assert adv.fell is None and adv.samples[-1, 2] < 1.5  # it did fall through the air
    energy = np.array([hc.mechanical_energy(row[1:11], pa) for row in adv.samples])
    kinetic_scale = 0.5 * p.total_mass * 0.5**2
    assert np.abs(energy - energy[0]).max() < 1e-6 * kinetic_scale + 1e-9 * abs(energy[0])
    # while gravity alone acts, the walker does gain kinetic energy (the check is not vacuous)
    assert abs(adv.samples[-1, 6]) > 1.0


def test_energy_is_dissipated_while_walking():
    p = load_params("table5_1")
    pa = p.as_array()
    r = simulate(p, duration=6.0, sample_rate=200)
    # a step of a periodic gait loses, to contact damping and friction, the potential energy of the descent
    s = r.heel_strikes
    e = [hc.mechanical_energy(h.sample[1:11], pa) + 0.0 for h in s[-3:]]
    assert e[1] < e[0] and e[2] < e[1]


def test_leg_swap_symmetry():
    p = load_params("table5_1")
    q = np.array(p.initial_state_hunt_crossley)
    mirrored = q[[0, 1, 3, 2, 4, 5, 7, 6, 9, 8]]
    a = simulate(p, duration=8.0, initial_state=q)
    b = simulate(p, duration=8.0, initial_state=mirrored)
    assert len(a.steps) == len(b.steps) > 10
    for sa, sb in zip(a.steps, b.steps):
        assert sa.stance_leg != sb.stance_leg
        assert sb.step_period == pytest.approx(sa.step_period, rel=1e-6)  # to the integrator tolerance
        assert sb.step_length == pytest.approx(sa.step_length, rel=1e-6)
    # on the settled gait a left step equals a right step: period one, not a limp
    last = a.steps[-2:]
    assert last[0].stance_leg != last[1].stance_leg
    assert last[0].step_length == pytest.approx(last[1].step_length, rel=1e-6)


@pytest.fixture(scope="module")
def fine_trajectory():
    p = load_params("table5_1")
    r = simulate(p, duration=8.0, sample_rate=10000)
    pa = p.as_array()
    forces = np.array([hc.contact_forces(row[1:11], pa, int(row[11]), row[12] > 0.5, False) for row in r.samples])
    return p, r, forces


def test_single_support_normal_force_settles_near_the_weight(fine_trajectory):
    p, r, forces = fine_trajectory
    t = r.samples[:, 0]
    weight = p.total_mass * p.gravity * np.cos(p.ramp_angle)
    n = forces[:, 0] + forces[:, 1]
    single = ((forces[:, 0] > 0) ^ (forces[:, 1] > 0)) & (t > t[-1] - 4.0)
    for h in r.heel_strikes:  # leave out the heel-strike transient (figure 5.2)
        single &= ~((t > h.time - 0.03) & (t < h.time + 0.1))
    assert n[single].mean() == pytest.approx(weight, rel=0.1)
    assert n[single].min() > 0.5 * weight
    # and the heel strike itself is a spike of several body weights
    assert n.max() > 2.0 * weight


def test_double_support_exists_and_is_short(fine_trajectory):
    p, r, forces = fine_trajectory
    t = r.samples[:, 0]
    late = t > t[-1] - 4.0
    both = (forces[:, 0] > 0) & (forces[:, 1] > 0)
    fraction = both[late].mean()
    assert 0.0 < fraction < 0.05
    # one double-support interval per step
    edges = np.count_nonzero(np.diff(both[late].astype(int)) == 1)
    steps_in_window = sum(1 for h in r.heel_strikes if h.time > t[-1] - 4.0)
    assert abs(edges - steps_in_window) <= 1


def _stance_slip(params, duration=5.0):
    pa = params.as_array()
    r = simulate(params, duration=duration, sample_rate=20000)
    t = r.samples[:, 0]
    dt = t[1] - t[0]
    out = []
    for h in r.heel_strikes[-3:-1]:
        rows = r.samples[(t >= h.time) & (t < h.time + 0.5)]
        n = np.array([hc.contact_forces(q[1:11], pa, int(q[11]), q[12] > 0.5, False)[h.leg] for q in rows])
        v = np.array([hc.slip_velocity(q[1:11], pa, h.leg) for q in rows])
        peak = int(np.argmax(n))
        off = peak + int(np.argmax(n[peak:] == 0)) if np.any(n[peak:] == 0) else len(n)
        out.append((abs(v[:peak].sum() * dt), np.abs(np.cumsum(v[peak:off]) * dt).max()))
    return np.array(out)


def test_with_large_friction_the_foot_only_micro_slips():
    """mu -> large: once the heel-strike force has built up the stance foot moves no more than the bristle's
    largest deflection mu_s/sigma_0; with the thesis's mu the foot visibly slides during the impact (5.2)."""
    sticky = load_params("table5_1", static_friction=5.0, coulomb_friction=5.0)
    slip = _stance_slip(sticky)
    assert slip[:, 1].max() < sticky.static_friction / sticky.bristle_stiffness
    normal = _stance_slip(load_params("table5_1"))
    assert normal[:, 0].min() > 3.0 * slip[:, 0].max()  # sliding during the impact with mu = 0.38/0.30
    assert normal[:, 0].min() > 1e-4
