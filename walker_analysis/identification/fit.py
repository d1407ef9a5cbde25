"""The fit: scipy.optimize.least_squares (trust-region reflective, bounds, scaled variables, the sparse Jacobian
solved by LSMR) over the model parameters and the segment states of :class:`~.shooting.ShootingProblem`.

Two stages: the segment states alone, each segment on its own with the parameters at their start (a cheap
per-step fit that starts the segments on the model's trajectories), then everything together.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from .shooting import NS, STATE_INDEX, ShootingProblem

StopCallback = Callable[[], bool]
ProgressCallback = Callable[[str], None]


class FitInterrupted(Exception):
    """Ctrl-C during the fit: nothing is a result."""


@dataclass(frozen=True)
class FitSettings:
    max_nfev: int = 40  # least_squares evaluations (each with a Jacobian) of the joint stage
    prefit_nfev: int = 15  # per segment, the state-only stage
    ftol: float = 1e-6
    xtol: float = 1e-6
    gtol: float = 1e-8


@dataclass
class FitOutcome:
    x: np.ndarray
    cost: float  # 0.5 sum r^2 (weighted)
    residual: np.ndarray
    jacobian: object  # scipy sparse, at x
    converged: bool
    status: int
    message: str
    nfev: int
    njev: int
    segment_simulations: int
    wall_s: float
    stage_wall_s: dict[str, float] = field(default_factory=dict)


def _guard(problem: ShootingProblem, stop: StopCallback | None, progress: ProgressCallback | None, label: str):
    calls = {"n": 0, "t": time.monotonic()}

    def fun(x: np.ndarray) -> np.ndarray:
        if stop is not None and stop():
            raise FitInterrupted
        r = problem.residual(x)
        calls["n"] += 1
        if progress is not None and time.monotonic() - calls["t"] > 2.0:
            calls["t"] = time.monotonic()
            progress(f"{label}: evaluation {calls['n']}, cost {0.5 * float(r @ r):.6g}")
        return r

    def jac(x: np.ndarray):
        if stop is not None and stop():
            raise FitInterrupted
        return problem.jacobian(x)

    return fun, jac


def prefit_states(
    problem: ShootingProblem,
    x: np.ndarray,
    settings: FitSettings,
    stop: StopCallback | None = None,
    progress: ProgressCallback | None = None,
) -> np.ndarray:
    """Each segment's state fitted to its own measurements (no continuity), the parameters as in x."""
    x = x.copy()
    p = problem.packed(x[: problem.n_free])
    lo, hi = problem.bounds()
    for k in range(problem.n_seg):
        if stop is not None and stop():
            raise FitInterrupted
        cols = slice(problem.n_free + NS * k, problem.n_free + NS * (k + 1))

        def fun(s: np.ndarray, k: int = k) -> np.ndarray:
            q = np.zeros(10)
            q[STATE_INDEX] = s
            return problem.segment_residual(problem.segment_output(p, q, k), k, None)

        r0 = fun(x[cols])
        sol = least_squares(
            fun,
            x[cols],
            method="trf",
            x_scale=problem.x_scale()[cols],
            max_nfev=settings.prefit_nfev,
            bounds=(lo[cols], hi[cols]),
            diff_step=1e-7,
        )
        if sol.cost < 0.5 * float(r0 @ r0):
            x[cols] = sol.x
        if progress is not None and (k + 1) % 10 == 0:
            progress(f"segment states: {k + 1}/{problem.n_seg}")
    return x


def run_fit(
    problem: ShootingProblem,
    x0: np.ndarray,
    settings: FitSettings | None = None,
    *,
    fixed: dict[int, float] | None = None,
    prefit: bool = True,
    stop: StopCallback | None = None,
    progress: ProgressCallback | None = None,
    final_jacobian: bool = True,
) -> FitOutcome:
    """Fit from x0. ``fixed``: {index of a free parameter: u} held at that value (the profile likelihood);
    ``final_jacobian``: the Jacobian at the optimum (for the uncertainty; None without it)."""
    s = settings or FitSettings()
    t_start = time.monotonic()
    sims0 = problem.evaluations
    stages: dict[str, float] = {}
    x = x0.copy()
    fixed = fixed or {}
    for i, v in fixed.items():
        x[i] = v
    if prefit:
        x = prefit_states(problem, x, s, stop, progress)
        stages["segment states"] = time.monotonic() - t_start
    free_idx = np.array([i for i in range(problem.n_vars) if i not in fixed])
    lo, hi = problem.bounds()
    n = problem.n_free
    x[:n] = np.clip(x[:n], lo[:n] + 1e-9, hi[:n] - 1e-9)
    fun_all, jac_all = _guard(problem, stop, progress, "joint fit")

    def full(z: np.ndarray) -> np.ndarray:
        y = x.copy()
        y[free_idx] = z
        return y

    def fun(z: np.ndarray) -> np.ndarray:
        return fun_all(full(z))

    def jac(z: np.ndarray):
        return jac_all(full(z))[:, free_idx]

    t_joint = time.monotonic()
    sol = least_squares(
        fun,
        x[free_idx],
        jac=jac,
        bounds=(lo[free_idx], hi[free_idx]),
        method="trf",
        x_scale=problem.x_scale()[free_idx],
        tr_solver="lsmr",
        max_nfev=s.max_nfev,
        ftol=s.ftol,
        xtol=s.xtol,
        gtol=s.gtol,
    )
    stages["joint fit"] = time.monotonic() - t_joint
    x_opt = full(sol.x)
    r = problem.residual(x_opt)
    J = problem.jacobian(x_opt) if final_jacobian else None
    converged = sol.status > 0
    return FitOutcome(
        x_opt,
        0.5 * float(r @ r),
        r,
        J,
        converged,
        int(sol.status),
        str(sol.message),
        int(sol.nfev),
        int(sol.njev or 0),
        problem.evaluations - sims0,
        time.monotonic() - t_start,
        stages,
    )
