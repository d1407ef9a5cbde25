"""The monitor's figure, rendered headless (Agg) from a known trial: what is drawn matches the analysis."""

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from walker_analysis.gait import WalkerGeometry, acceleration_magnitude, analyze_arrays  # noqa: E402
from walker_analysis.nodes.monitor_plot import MonitorData, MonitorFigure  # noqa: E402
from walker_sim.params import load_params  # noqa: E402
from walker_sim.sensors import SensorConfig, SensorModel  # noqa: E402
from walker_sim.simulation import simulate  # noqa: E402


@pytest.fixture(scope="module")
def trial():
    p = load_params("table5_1")
    r = simulate(p, "hunt_crossley", 12.0, sample_rate=1000)
    out = SensorModel(SensorConfig(seed=1), p.ramp_angle, p.gravity, 1e-3).read(r.samples)
    t = r.samples[:, 0]
    analysis = analyze_arrays(t, out["encoder_angles"], t, out["specific_force"], WalkerGeometry.from_params(p))
    alpha = out["encoder_angles"][:, 0] - out["encoder_angles"][:, 1]
    return t, alpha, acceleration_magnitude(out["specific_force"]), analysis


def test_figure_shows_every_strike_in_the_window_at_its_peak(trial, tmp_path):
    t, alpha, accel, analysis = trial
    steps = analysis.steps
    strikes = analysis.strikes[:, 0]
    data = MonitorData(
        times=t,
        alpha=alpha,
        accel=accel,
        strike_times=strikes,
        step_index=[s.index for s in steps],
        step_period=[s.step_period for s in steps],
        step_length=[s.step_length for s in steps],
        hip_velocity=[s.hip_velocity for s in steps],
    )
    fig = MonitorFigure(window=5.0)
    fig.update(data)
    in_window = np.count_nonzero((strikes >= t[-1] - 5.0) & (strikes <= t[-1]))
    assert in_window >= 9
    assert fig.strike_marker_count == in_window
    # markers sit on the acceleration peaks, far above the signal level
    assert np.all(np.asarray(fig.strike_markers.get_ydata()) > 3 * np.median(accel))
    # the signal lines hold the last 5 s (plotted as time before the newest sample), in degrees for alpha
    xs = np.asarray(fig.line_alpha.get_xdata())
    assert xs[0] >= -5.0 - 1e-9 and xs[-1] == 0.0
    np.testing.assert_allclose(np.asarray(fig.strike_markers.get_xdata()) + t[-1], fig.strike_times_drawn)
    assert np.max(np.abs(fig.line_alpha.get_ydata())) == pytest.approx(np.degrees(np.abs(alpha[t >= t[-1] - 5]).max()))
    # one point per step in each metric panel
    for line, values in zip(
        fig.step_lines,
        ([s.step_period for s in steps], [s.step_length for s in steps], [s.hip_velocity for s in steps]),
    ):
        assert len(line.get_xdata()) == len(steps)
        np.testing.assert_allclose(line.get_ydata(), values)
    fig.draw()  # the live path (blitting) draws without error headless too
    path = fig.save_png(tmp_path / "monitor.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 20_000
