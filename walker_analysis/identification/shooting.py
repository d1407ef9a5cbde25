"""The multiple-shooting residual of a fit: every step simulated from its own free initial state.

Segment k runs the Hunt-Crossley + LuGre model (walker_sim's compiled Rodas4 loop, ``hc_integrator.advance``)
from the measured heel strike t_k to the next one t_{k+1}. Its initial state s_k (hip height y, leg angles
theta1/2, hip velocity xdot/ydot, leg rates, the LuGre bristle states z1/z2, which carry a sticking foot's
tangential load and a swinging foot's saturated mu_c / sigma_0) is a free variable of the fit; x = 0 (the dynamics
do not depend on it). The support mode at t_k is the model's own at
a heel strike: the old stance leg in stance with double support armed (2.3.2, Fig. 2.4), so the segment starts
the same whether the model's touchdown is just before or just after t_k (``Simulator.handoff`` does the same).

The residual vector, each entry divided by its channel's noise (so the cost is a chi-square):

* encoders: model theta1, theta2 minus the encoder angles at every sample of the segment;
* accelerometer: the model's specific force on leg 1 (x, y; mean acceleration over the sample interval, as
  walker_sim.sensors) minus the measured one, away from the heel strikes (``DataSettings.impact_guard``);
* heel strike: the model's next touchdown time minus the measured t_{k+1};
* continuity: the model state at t_{k+1} minus s_{k+1} over :data:`CONTINUITY_SIGMA` (a stiff penalty that ties
  the segments into one trajectory; its defects are reported after the fit).

The Jacobian is block sparse: segment k's rows depend on s_k and the model parameters only (and its continuity
rows on s_{k+1}, exactly -1/sigma). :meth:`ShootingProblem.jacobian` builds it by forward differences segment by
segment (9 + n_free segment simulations per segment, the cost of 9 + n_free simulations of the whole trial).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from walker_sim import hc_integrator as integ
from walker_sim import hunt_crossley as hc
from walker_sim.params import P
from walker_sim.sensors import mount_point_velocity

from .data import TrialSteps
from .parameters import ParameterMap

STATE_INDEX = np.array([1, 2, 3, 4, 5, 6, 7, 8, 9])  # y, theta1, theta2, xdot, ydot, theta1dot, theta2dot, z1, z2
STATE_NAMES = ("y", "theta1", "theta2", "xdot", "ydot", "theta1_dot", "theta2_dot", "z1", "z2")
NS = STATE_INDEX.size
#: Continuity penalty scale per state (m, rad, rad, m/s, m/s, rad/s, rad/s, m, m): a tenth of what one encoder
#: count (8.7e-4 rad) and its rate over 10 ms stand for; the bristles (z ~ mu_c / sigma_0 = 3e-6 m) to 1e-8 m.
CONTINUITY_SIGMA = np.array([2e-6, 1e-4, 1e-4, 1e-3, 1e-3, 1e-2, 1e-2, 1e-8, 1e-8])
#: Forward-difference steps: states (SI) and the scaled parameters u.
STATE_STEP = np.array([1e-6, 1e-5, 1e-5, 1e-4, 1e-4, 1e-4, 1e-4, 1e-9, 1e-9])
PARAM_STEP = 1e-3
#: Bounds of the segment states (m, rad, m/s, rad/s, m): a walker on its feet; the bristles within twice the
#: sliding steady state of a friction coefficient of 1 (sigma_0 = 1e5 1/m), so that no trial point explodes.
STATE_LOW = np.array([0.0, -1.2, -1.2, -5.0, -5.0, -20.0, -20.0, -2e-5, -2e-5])
STATE_HIGH = np.array([5.0, 1.2, 1.2, 5.0, 5.0, 20.0, 20.0, 2e-5, 2e-5])
STRIKE_MARGIN = 0.25  # x the segment's length: how far past t_{k+1} the next touchdown is looked for
FAILED_RESIDUAL = 1e3  # residual of every entry of a segment whose integration failed
RTOL = 1e-8


@dataclass
class SegmentOutput:
    theta: np.ndarray  # (n, 2) at the segment's sample times
    force: np.ndarray  # (k, 2) specific force at the accelerometer samples
    end_state: np.ndarray  # (NS,) at t1
    strike_time: float  # s, the model's next touchdown (nan: none within the margin)
    ok: bool


def simulate_segment(
    p: np.ndarray,
    state: np.ndarray,
    support: tuple[int, bool],
    t0: float,
    t1: float,
    times: np.ndarray,
    rtol: float = RTOL,
) -> tuple[np.ndarray, float, bool]:
    """Rows [t, Q(10), stance, double] of the model at ``times`` (in [t0, t1)) and at t1 (last row), the time of
    its first heel strike after t0 (nan when none comes before t1 + STRIKE_MARGIN (t1 - t0)), and success."""
    stance, double = int(support[0]), bool(support[1])
    y = np.array(state, dtype=np.float64)
    ctrl = np.zeros(integ.CTRL_SIZE)
    ctrl[integ.CTRL_T] = t0
    ctrl[integ.CTRL_H] = 1e-5
    ctrl[integ.CTRL_STANCE] = stance
    ctrl[integ.CTRL_DOUBLE] = 1.0 if double else 0.0
    f = hc.rhs(y, p, stance, double, False)
    atol = integ.default_atol(1.0)
    sample_times = np.append(times, t1)
    samples = np.zeros((sample_times.size, 13))
    events = np.zeros((1, integ.EV_SIZE))
    written, strike = 0, math.nan
    t_limit = t1 + STRIKE_MARGIN * (t1 - t0)
    for _ in range(8):
        target = t1 if written < sample_times.size else t_limit
        want = 1 if math.isnan(strike) else 0
        status, n_samples, n_events = integ.advance(
            y,
            f,
            ctrl,
            p,
            False,
            target,
            rtol,
            atol,
            0.01,
            sample_times[written:],
            samples[written:],
            events,
            want if want else 1,
        )
        written += n_samples
        if n_events and math.isnan(strike):
            strike = float(events[0, integ.EV_TIME])
        if status != integ.STATUS_OK:
            return samples, strike, written >= sample_times.size
        if written >= sample_times.size and (not math.isnan(strike) or ctrl[integ.CTRL_T] >= t_limit):
            break
    return samples, strike, written >= sample_times.size


def specific_force_xy(rows: np.ndarray, distance: float, ramp_angle: float, gravity: float) -> np.ndarray:
    """(n - 1, 2) specific force on leg 1's mount point between consecutive rows (walker_sim.sensors'
    accelerometer: mean acceleration over the interval minus gravity, in the leg frame)."""
    vel = mount_point_velocity(rows, distance)
    with np.errstate(divide="ignore", invalid="ignore"):  # rows of a failed integration: NaN, rejected
        acc = np.diff(vel, axis=0) / np.diff(rows[:, 0])[:, None]
    f = acc - gravity * np.array([math.sin(ramp_angle), -math.cos(ramp_angle)])
    th = rows[1:, 3]
    return np.column_stack((f[:, 0] * np.cos(th) + f[:, 1] * np.sin(th), -f[:, 0] * np.sin(th) + f[:, 1] * np.cos(th)))


class ShootingProblem:
    """Residual and Jacobian of the fit over the segments of one trial (or several, concatenated)."""

    def __init__(
        self,
        trial: TrialSteps,
        pmap: ParameterMap,
        *,
        accelerometer: bool = True,
        heel_strikes: bool = True,
        strike_sigma: float = 1e-3,
        accel_mount_distance: float = 0.10,
        rtol: float = RTOL,
    ):
        self.trial = trial
        self.pmap = pmap
        self.base = pmap.start.as_array()  # the start parameter set (geometry, masses, fixed parameters)
        self.segments = trial.segments
        self.n_seg = len(self.segments)
        self.use_accel = bool(accelerometer) and math.isfinite(trial.noise.get("accelerometer", math.nan))
        self.use_strikes = bool(heel_strikes)
        self.sigma_enc = float(trial.noise["encoders"])
        self.sigma_acc = float(trial.noise.get("accelerometer", math.nan))
        self.sigma_strike = float(strike_sigma)
        self.mount = float(accel_mount_distance)
        self.rtol = float(rtol)
        self.n_free = pmap.size
        self.n_vars = self.n_free + NS * self.n_seg
        # residual layout per segment: [encoders 2n | accel 2k | strike 1 | continuity NS (not the last)]
        self.blocks: list[slice] = []
        self.channel_rows: dict[str, list[np.ndarray]] = {
            "encoders": [],
            "accelerometer": [],
            "heel_strike": [],
            "continuity": [],
        }
        row = 0
        for k, seg in enumerate(self.segments):
            start = row
            n2 = 2 * seg.times.size
            self.channel_rows["encoders"].append(np.arange(row, row + n2))
            row += n2
            if self.use_accel:
                k2 = 2 * seg.accel_index.size
                self.channel_rows["accelerometer"].append(np.arange(row, row + k2))
                row += k2
            if self.use_strikes:
                self.channel_rows["heel_strike"].append(np.arange(row, row + 1))
                row += 1
            if k < self.n_seg - 1:
                self.channel_rows["continuity"].append(np.arange(row, row + NS))
                row += NS
            self.blocks.append(slice(start, row))
        self.n_residuals = row
        self.evaluations = 0  # segment simulations
        self._cache: tuple[bytes, np.ndarray] | None = None

    # --- variables ------------------------------------------------------------------------------
    def initial_vector(self, u0: np.ndarray | None = None) -> np.ndarray:
        x = np.zeros(self.n_vars)
        x[: self.n_free] = 0.0 if u0 is None else u0
        for k, seg in enumerate(self.segments):
            x[self.n_free + NS * k : self.n_free + NS * k + NS] = seg.state_guess[STATE_INDEX]
        return x

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo = np.concatenate((self.pmap.bounds()[0], np.tile(STATE_LOW, self.n_seg)))
        hi = np.concatenate((self.pmap.bounds()[1], np.tile(STATE_HIGH, self.n_seg)))
        lo[self.n_free :] = np.minimum(lo[self.n_free :], self._guesses() - 1e-12)
        hi[self.n_free :] = np.maximum(hi[self.n_free :], self._guesses() + 1e-12)
        return lo, hi

    def _guesses(self) -> np.ndarray:
        return np.concatenate([seg.state_guess[STATE_INDEX] for seg in self.segments])

    def x_scale(self) -> np.ndarray:
        """Typical size of each variable: 1 for u, the continuity scale x 100 for the states."""
        return np.concatenate((np.full(self.n_free, 0.1), np.tile(CONTINUITY_SIGMA * 100.0, self.n_seg)))

    def state(self, x: np.ndarray, k: int) -> np.ndarray:
        q = np.zeros(10)
        q[STATE_INDEX] = x[self.n_free + NS * k : self.n_free + NS * k + NS]
        return q

    def packed(self, u: np.ndarray) -> np.ndarray:
        return self.pmap.packed(u, self.base)

    # --- residuals ------------------------------------------------------------------------------
    def segment_output(self, p: np.ndarray, q: np.ndarray, k: int) -> SegmentOutput:
        seg = self.segments[k]
        rows, strike, ok = simulate_segment(p, q, seg.support, seg.t0, seg.t1, seg.times, self.rtol)
        self.evaluations += 1
        n = seg.times.size
        theta = rows[:n, 3:5]
        force = np.zeros((0, 2))
        if self.use_accel and seg.accel_index.size:
            ramp = p[P["ramp_angle"]]
            f_all = specific_force_xy(rows[:n], self.mount, ramp, p[P["gravity"]])
            force = f_all[seg.accel_index - 1]
        return SegmentOutput(theta, force, rows[n, 1 + STATE_INDEX], strike, ok and bool(np.all(np.isfinite(rows))))

    def segment_residual(self, out: SegmentOutput, k: int, q_next: np.ndarray | None) -> np.ndarray:
        seg = self.segments[k]
        size = self.blocks[k].stop - self.blocks[k].start - (NS if q_next is None and k < self.n_seg - 1 else 0)
        if not out.ok:
            return np.full(size, FAILED_RESIDUAL)
        parts = [((out.theta - seg.theta) / self.sigma_enc).ravel()]
        if self.use_accel:
            parts.append(((out.force - seg.accel) / self.sigma_acc).ravel())
        if self.use_strikes:
            t_model = out.strike_time if math.isfinite(out.strike_time) else seg.t1 + STRIKE_MARGIN * (seg.t1 - seg.t0)
            parts.append(np.array([(t_model - seg.next_strike) / self.sigma_strike]))
        if q_next is not None:
            parts.append((out.end_state - q_next[STATE_INDEX]) / CONTINUITY_SIGMA)
        r = np.concatenate(parts)
        return np.where(np.isfinite(r), r, FAILED_RESIDUAL)

    def residual(self, x: np.ndarray) -> np.ndarray:
        key = x.tobytes()
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1].copy()
        p = self.packed(x[: self.n_free])
        r = np.empty(self.n_residuals)
        for k in range(self.n_seg):
            out = self.segment_output(p, self.state(x, k), k)
            q_next = self.state(x, k + 1) if k < self.n_seg - 1 else None
            r[self.blocks[k]] = self.segment_residual(out, k, q_next)
        self._cache = (key, r.copy())
        return r

    def jacobian(self, x: np.ndarray) -> sp.csr_matrix:
        """Forward differences, segment by segment (see the module docstring)."""
        r0 = self.residual(x)
        u = x[: self.n_free]
        p0 = self.packed(u)
        p_steps = []
        for i in range(self.n_free):
            du = np.zeros(self.n_free)
            du[i] = PARAM_STEP
            p_steps.append(self.packed(u + du))
        rows, cols, vals = [], [], []
        for k in range(self.n_seg):
            blk = self.blocks[k]
            base = r0[blk]
            q = self.state(x, k)
            q_next = self.state(x, k + 1) if k < self.n_seg - 1 else None
            local_rows = np.arange(blk.start, blk.stop)
            for i in range(self.n_free):
                d = (self.segment_residual(self.segment_output(p_steps[i], q, k), k, q_next) - base) / PARAM_STEP
                nz = np.nonzero(d)[0]
                rows.append(local_rows[nz])
                cols.append(np.full(nz.size, i))
                vals.append(d[nz])
            for j in range(NS):
                qj = q.copy()
                qj[STATE_INDEX[j]] += STATE_STEP[j]
                d = (self.segment_residual(self.segment_output(p0, qj, k), k, q_next) - base) / STATE_STEP[j]
                col = self.n_free + NS * k + j
                nz = np.nonzero(d)[0]
                rows.append(local_rows[nz])
                cols.append(np.full(nz.size, col))
                vals.append(d[nz])
            if q_next is not None:
                # the continuity rows' derivative by s_{k+1}: exactly -1 / sigma
                cont = local_rows[-NS:]
                rows.append(cont)
                cols.append(self.n_free + NS * (k + 1) + np.arange(NS))
                vals.append(-1.0 / CONTINUITY_SIGMA)
        J = sp.csr_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(self.n_residuals, self.n_vars)
        )
        return J
