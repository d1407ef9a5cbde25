"""Benettin's Lyapunov spectrum (thesis 4.2): against the Floquet exponents of the same
gait, Liouville's trace identity, checkpoint/resume, and the cap a long fixed re-orthonormalisation interval
puts on the most negative exponents."""

from __future__ import annotations

import numpy as np
import pytest

from walker_analysis.stability.cycle import limit_cycle as lc
from walker_analysis.stability.lyapunov import benettin as ly
from walker_sim.params import load_params

pytestmark = pytest.mark.slow  # a numerical study or CLI runs of several seconds each


@pytest.fixture(scope="module")
def params():
    return load_params("table5_1")


@pytest.fixture(scope="module")
def cycle(params):
    outcome = lc.find_limit_cycle(params, np.array(params.initial_state_hunt_crossley))
    assert outcome.found, outcome.message
    return outcome.cycle


@pytest.fixture(scope="module")
def run30(params, cycle):
    return ly.lyapunov_spectrum(params, cycle.fixed_point, 30.0, (0, True))


def test_running_exponents_are_saved(run30):
    assert run30.status == "done"
    assert run30.times.shape == (30,) and run30.running.shape == (30, 10)
    assert np.all(np.diff(run30.times) > 0) and run30.times[-1] == pytest.approx(30.0)
    # Gram-Schmidt keeps them ordered; the first column, e_x, is invariant (x never enters the dynamics)
    assert run30.exponents[0] == 0.0
    assert np.all(np.diff(run30.exponents[1:]) <= 1e-9)


@pytest.fixture(scope="module")
def all_ten(params, cycle, tmp_path_factory):
    """5 s both ways: every exponent by Gram-Schmidt pieces, and the last one by Liouville (the default)."""
    ck = tmp_path_factory.mktemp("lyap") / "liouville.npz"
    full = ly.lyapunov_spectrum(params, cycle.fixed_point, 5.0, (0, True), ly.LyapunovSettings(liouville_last=False))
    liouville = ly.lyapunov_spectrum(params, cycle.fixed_point, 5.0, (0, True), checkpoint=ck)
    with np.load(ck) as d:
        basis = d["basis"].copy()
    return full, liouville, basis


def test_sum_of_exponents_is_the_mean_trace(run30, cycle, all_ten):
    full, _, _ = all_ten
    # Liouville: with all ten resolved by Gram-Schmidt, their sum is the mean divergence independently
    assert full.exponents.sum() == pytest.approx(full.trace_mean, rel=1e-6)
    assert run30.exponents.sum() == pytest.approx(run30.trace_mean, rel=1e-6)
    # on the cycle, the trajectory's time average is the cycle's
    assert run30.trace_mean == pytest.approx(cycle.trace_mean, rel=1e-3)


def test_the_last_exponent_from_liouville_is_the_resolved_one(all_ten):
    full, liouville, basis = all_ten
    assert liouville.status == full.status == "done"
    # nine columns propagated instead of ten: ~1/4 of the Gram-Schmidt pieces
    assert liouville.reorthonormalisations < 0.4 * full.reorthonormalisations
    assert liouville.exponents[0] == full.exponents[0] == 0.0
    assert np.allclose(liouville.exponents[1:], full.exponents[1:], rtol=1e-4, atol=1e-6)
    # ... from the first second on (the start differs by a few e-folds in the bristle pair, decaying like 1/t)
    assert np.allclose(liouville.running, full.running, rtol=2e-4, atol=1e-6)
    assert np.allclose(liouville.running[:, :8], full.running[:, :8], rtol=1e-9, atol=1e-9)
    # the unpropagated column is kept as the complement: the basis stays orthonormal (a piece's columns are
    # orthogonal to ~eps e^PIECE_SPREAD = 1e-7; the complement to the others to rounding)
    assert np.allclose(basis.T @ basis, np.eye(10), atol=1e-7)
    assert np.abs(basis[:, :9].T @ basis[:, 9]).max() < 1e-13


def test_benettin_agrees_with_floquet(run30, cycle):
    lam, fl = run30.exponents, cycle.floquet_exponents
    # the contact and bristle modes converge within seconds (their 1/t transient is small against them)
    assert np.allclose(lam[5:], fl[5:], rtol=0.01)
    # the slow ones converge like 1/t: after 30 s within 10 %, the neutral ones within 0.2 1/s
    assert np.allclose(lam[2:5], fl[2:5], rtol=0.1)
    assert np.all(np.abs(lam[:2]) < 0.2)
    assert lam[0] == 0.0 or abs(lam[0]) < 0.2


def test_resume_continues_the_same_run(params, cycle, tmp_path):
    straight = ly.lyapunov_spectrum(params, cycle.fixed_point, 4.0, (0, True))
    ck = tmp_path / "ck.npz"
    first = ly.lyapunov_spectrum(params, cycle.fixed_point, 2.0, (0, True), checkpoint=ck)
    assert first.duration == pytest.approx(2.0) and ck.exists()
    resumed = ly.lyapunov_spectrum(params, cycle.fixed_point, 4.0, (0, True), checkpoint=ck, resume=True)
    assert resumed.times.shape == straight.times.shape
    assert np.allclose(resumed.running, straight.running, rtol=1e-10, atol=1e-12)


def test_checkpoint_of_other_settings_or_format_is_refused(params, cycle, tmp_path):
    ck = tmp_path / "ck.npz"
    ly.lyapunov_spectrum(params, cycle.fixed_point, 1.0, (0, True), checkpoint=ck)
    with pytest.raises(ValueError, match="rtol"):
        ly.lyapunov_spectrum(
            params, cycle.fixed_point, 2.0, (0, True), ly.LyapunovSettings(rtol=1e-7), checkpoint=ck, resume=True
        )
    old = tmp_path / "old.npz"
    np.savez(old, format="walker_lyapunov/0", y=np.zeros(10))
    with pytest.raises(ValueError, match="format"):
        ly.lyapunov_spectrum(params, cycle.fixed_point, 2.0, (0, True), checkpoint=old, resume=True)


def test_fixed_reorthonormalisation_interval_caps_the_fastest_exponents(params, cycle):
    # the thesis re-orthonormalised at a fixed t_step: a column contracted below eps against the others is
    # rounded away, so nothing below ~ln(eps)/t_step is resolved (-7200 1/s for 5 ms)
    capped = ly.lyapunov_spectrum(params, cycle.fixed_point, 3.0, (0, True), ly.LyapunovSettings(reorth_interval=0.005))
    floor = np.log(np.finfo(float).eps) / 0.005
    assert np.all(capped.exponents[-2:] > 1.3 * floor)
    assert np.all(cycle.floquet_exponents[-2:] < 5 * floor)
    # the modes it can resolve are unaffected
    assert capped.exponents[5:8] == pytest.approx(cycle.floquet_exponents[5:8], rel=0.02)


def test_a_fall_ends_the_run_with_a_typed_status(params):
    falling = np.array(params.initial_state_hunt_crossley)
    falling[6] = 12.0
    res = ly.lyapunov_spectrum(params, falling, 5.0)
    assert res.status == "fell" and "fell at t" in res.message


def test_thesis_table_as_read():
    t = ly.THESIS_TABLE_5_4
    assert t.shape == (10,) and t[0] == 0.0 and np.all(np.diff(t[2:]) < 1e-3)
