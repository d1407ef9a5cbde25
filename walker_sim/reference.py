"""Reference path for the proposed model: a plain-numpy RHS written straight from the printed matrices
(2.10)-(2.13) with a dense ``numpy.linalg.solve``, integrated by scipy's BDF (the ode15s analogue of
thesis 2.3.1) with scipy's own finite-difference Jacobian.

It shares nothing numerical with the fast path (:mod:`walker_sim.hunt_crossley` +
:mod:`walker_sim.hc_integrator`) — only the support state machine of 2.3.2 — so agreement between
the two checks the closed-form solve, the analytic Jacobian and the Rodas4 integrator together.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import BDF, LSODA, OdeSolver

from . import hunt_crossley as hc
from .params import WalkerParams
from .samples import SAMPLE_WIDTH, HeelStrike


def _foot(p: WalkerParams, theta: float) -> tuple[float, float]:
    """(2.14): contact point offset (down the ramp) and depth below the hip."""
    cx = p.leg_length * math.sin(theta) - p.foot_radius * math.sin(theta - p.foot_offset)
    cy = p.leg_length * math.cos(theta) - p.foot_radius * (math.cos(theta - p.foot_offset) - 1.0)
    return cx, cy


def reference_rhs(Q: np.ndarray, p: WalkerParams, stance: int, double_support: bool) -> np.ndarray:
    """dQ/dt of (2.25)-(2.29) with A = M (2.10), B = F - H - G (2.11)-(2.13), exact sign(v) LuGre."""
    x, y, th1, th2, xd, yd, w1, w2, z1, z2 = Q
    m, M, b = p.leg_mass, p.hip_mass, p.com_distance
    g, gam = p.gravity, p.ramp_angle
    A = np.array(
        [
            [M + 2 * m, 0.0, m * b * math.cos(th1), m * b * math.cos(th2)],
            [0.0, M + 2 * m, m * b * math.sin(th1), m * b * math.sin(th2)],
            [m * b * math.cos(th1), m * b * math.sin(th1), m * (b * b + p.radius_of_gyration**2), 0.0],
            [m * b * math.cos(th2), m * b * math.sin(th2), 0.0, m * (b * b + p.radius_of_gyration**2)],
        ]
    )
    H = np.array(
        [
            -m * b * (w1**2 * math.sin(th1) + w2**2 * math.sin(th2)),
            m * b * (w1**2 * math.cos(th1) + w2**2 * math.cos(th2)),
            0.0,
            0.0,
        ]
    )
    G = g * np.array(
        [
            -(M + 2 * m) * math.sin(gam),
            (M + 2 * m) * math.cos(gam),
            m * b * math.sin(th1 - gam),
            m * b * math.sin(th2 - gam),
        ]
    )
    F = np.zeros(4)
    zdot = np.zeros(2)
    for leg, (th, w, z) in enumerate(((th1, w1, z1), (th2, w2, z2))):
        cx, cy = _foot(p, th)
        height = y - cy  # (2.15)
        height_rate = yd + w * cx  # (2.16)
        v = xd + w * cy  # (2.24)
        stribeck = p.coulomb_friction + (p.static_friction - p.coulomb_friction) * math.exp(
            -((v / p.stribeck_velocity) ** 2)
        )
        zdot[leg] = v - p.bristle_stiffness * abs(v) * z / stribeck  # (2.22)
        if height < 0.0 and (leg == stance or double_support):  # fig. 2.6
            h, hd = -height, -height_rate  # (2.17), (2.18)
            n = max(0.0, p.contact_stiffness * h**1.5 + p.contact_damping * h**1.5 * hd)  # (2.19), (2.20)
            ff = -(p.bristle_stiffness * z + p.bristle_damping * zdot[leg]) * n  # (2.21)
            F[0] += ff
            F[1] += n
            F[2 + leg] += ff * cy + n * cx  # (2.13)
    qdd = np.linalg.solve(A, F - H - G)
    return np.concatenate(([xd, yd, w1, w2], qdd, zdot))


class ReferenceStepper:
    """Same interface as the fast steppers of :mod:`walker_sim.simulation`, on a scipy solver.

    Default: BDF on :func:`reference_rhs` with finite-difference Jacobians (the reference path).
    ``compiled_rhs=True`` swaps in the compiled RHS and analytic Jacobian of the fast path and ``method``
    may be "LSODA": the bench's intermediate candidate (compiled model, Python solver loop).
    """

    def __init__(
        self,
        params: WalkerParams,
        state: np.ndarray,
        rtol: float = 1e-8,
        atol_scale: float = 1.0,
        method: str = "BDF",
        compiled_rhs: bool = False,
    ):
        self.params = params
        self.method = {"BDF": BDF, "LSODA": LSODA}[method]
        self.compiled_rhs = compiled_rhs
        self.pa = params.as_array()
        self.stance = int(hc.initial_stance(np.asarray(state, dtype=np.float64)))
        self.double = False
        self.rtol = rtol
        self.atol = atol_scale * np.array([1e-9, 1e-9, 1e-9, 1e-9, 1e-8, 1e-8, 1e-8, 1e-8, 1e-13, 1e-13])
        self._t = 0.0
        self._y = np.array(state, dtype=np.float64)
        self._solver: OdeSolver | None = None
        self.steps = 0

    @property
    def time(self) -> float:
        return self._t

    @property
    def integrator_steps(self) -> int:
        return self.steps

    def _fun(self, t: float, y: np.ndarray) -> np.ndarray:
        if self.compiled_rhs:
            return hc.rhs(y, self.pa, self.stance, self.double, False)
        return reference_rhs(y, self.params, self.stance, self.double)

    def _jac(self, t: float, y: np.ndarray) -> np.ndarray:
        return hc.jacobian(y, self.pa, self.stance, self.double, False)

    def sample_now(self) -> np.ndarray:
        return np.concatenate(([self._t], self._y, [self.stance, 1.0 if self.double else 0.0]))

    def forces(self, sample: np.ndarray) -> tuple[float, float, float, float]:
        return hc.contact_forces(sample[1:11], self.pa, int(sample[11]), bool(sample[12] > 0.5), False)

    def advance(self, t_target: float, sample_times: np.ndarray):
        if self._solver is None or self._solver.t_bound < t_target:
            jac = self._jac if self.compiled_rhs else None
            self._solver = self.method(
                self._fun, self._t, self._y, t_bound=1e9, rtol=self.rtol, atol=self.atol, first_step=1e-6, jac=jac
            )
        solver = self._solver
        rows = []
        strikes = []
        i = 0
        fell = None
        while self._t < t_target:
            y0 = solver.y.copy()
            with np.errstate(over="ignore"):  # scipy's num_jac rescales its factors past overflow harmlessly
                message = solver.step()
            if solver.status == "failed":
                fell = f"solver failure: {message}"
                break
            self.steps += 1
            dense = solver.dense_output()
            t0, t1 = dense.t_old, dense.t
            if self.double:
                swing = 1 - self.stance
                if hc.contact_height(y0, self.pa, swing) > 0.0 >= hc.contact_height(solver.y, self.pa, swing):
                    lo, hi = t0, t1
                    for _ in range(60):
                        mid = 0.5 * (lo + hi)
                        if hc.contact_height(dense(mid), self.pa, swing) > 0.0:
                            lo = mid
                        else:
                            hi = mid
                    strikes.append(HeelStrike(hi, swing, np.concatenate(([hi], dense(hi), [swing, 1.0]))))
            while i < sample_times.size and sample_times[i] <= min(t1, t_target):
                rows.append(
                    np.concatenate(
                        ([sample_times[i]], dense(sample_times[i]), [self.stance, 1.0 if self.double else 0.0])
                    )
                )
                i += 1
            self._t, self._y = t1, solver.y.copy()
            self.stance, self.double = hc.update_support(self._y, self.pa, self.stance, self.double)
            if self._y[1] < 0.5 * self.params.leg_length or max(abs(self._y[2]), abs(self._y[3])) > 0.5 * math.pi:
                fell = "fell: the hip dropped below half the leg length or a leg passed 90 deg"
                break
        samples = np.array(rows) if rows else np.zeros((0, SAMPLE_WIDTH))
        return samples, strikes, fell
