"""Sensor models: encoder quantisation, the accelerometer's specific force, heel-strike spikes."""

import math

import numpy as np
import pytest

from walker_sim.params import ParameterError, load_params
from walker_sim.sensors import SensorConfig, SensorModel, quantize_encoder, specific_force
from walker_sim.simulation import simulate


def test_encoder_quantisation():
    counts, angle = quantize_encoder(np.array([0.0, 2 * math.pi / 7200 * 3.4, -1.0]), 7200)
    assert counts.tolist() == [0, 3, round(-7200 / (2 * math.pi))]
    assert angle[1] == pytest.approx(3 * 2 * math.pi / 7200)
    assert np.all(np.abs(angle - np.array([0.0, 2 * math.pi / 7200 * 3.4, -1.0])) <= math.pi / 7200 + 1e-15)


def test_still_accelerometer_reads_gravity_in_its_frame():
    p = load_params("table5_1")
    row = np.zeros((3, 13))
    row[:, 3] = 0.1  # leg 1 tilted forward, nothing moving
    f, _ = specific_force(row, None, 1e-3, 0.1, p.ramp_angle, p.gravity)
    assert np.linalg.norm(f[0]) == pytest.approx(p.gravity)
    # the leg is tilted by theta - gamma from the vertical
    assert math.atan2(f[0, 0], f[0, 1]) == pytest.approx(0.1 - p.ramp_angle)


def test_heel_strikes_are_spikes_in_the_accelerometer():
    p = load_params("table5_1")
    r = simulate(p, "hunt_crossley", 4.0, sample_rate=1000)
    model = SensorModel(SensorConfig(), p.ramp_angle, p.gravity, 1e-3)
    out = model.read(r.samples)
    mag = np.linalg.norm(out["specific_force"], axis=1)
    t = r.samples[:, 0]
    base = np.median(mag)
    assert base == pytest.approx(9.8, rel=0.1)
    for h in r.heel_strikes:
        window = (t > h.time - 0.002) & (t < h.time + 0.02)
        assert mag[window].max() > 3 * base
    # between strikes nothing comes close
    calm = np.ones_like(t, dtype=bool)
    for h in r.heel_strikes:
        calm &= ~((t > h.time - 0.01) & (t < h.time + 0.06))
    assert mag[calm].max() < 2 * base
    # the range clips at +-50 g
    clipped = SensorModel(SensorConfig(accel_range=20.0), p.ramp_angle, p.gravity, 1e-3).read(r.samples)
    assert np.abs(clipped["specific_force"]).max() <= 20.0


def test_inclinometer_reads_the_leg_angle_when_still_and_is_noisy_when_walking():
    p = load_params("table5_1")
    still = np.zeros((200, 13))
    still[:, 3] = 0.05
    model = SensorModel(SensorConfig(inclinometer_noise_std=0.0), p.ramp_angle, p.gravity, 1e-3)
    assert model.read(still)["inclination"][-1] == pytest.approx(0.05, abs=1e-9)
    r = simulate(p, "hunt_crossley", 4.0, sample_rate=1000)
    incl = SensorModel(SensorConfig(), p.ramp_angle, p.gravity, 1e-3).read(r.samples)["inclination"]
    error = incl - r.samples[:, 3]
    assert np.std(error) > math.radians(2)  # unusable under walking vibration (thesis 5.3)


def test_bad_sensor_config():
    with pytest.raises(ParameterError, match="encoder_counts_per_rev"):
        SensorConfig(encoder_counts_per_rev=0)
    with pytest.raises(ParameterError, match="accel_noise_std"):
        SensorConfig(accel_noise_std=-1.0)
