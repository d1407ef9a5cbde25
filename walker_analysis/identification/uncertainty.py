"""How sure the fit is: 95 % intervals from the Jacobian and the profile likelihood, correlations, and a verdict
per parameter.

* Jacobian: the Fisher information of the free parameters with the segment states eliminated (Schur complement
  of the state block of J^T J), scaled by the reduced chi-square s^2 = 2 cost / (m - n) (so a model that misses
  the data by more than the noise widens every interval). Its eigen-directions with an eigenvalue below
  :data:`SINGULAR_RATIO` x the largest are directions the data do not see: every parameter with a component of
  more than :data:`SINGULAR_COMPONENT` in one of them gets an infinite interval, never a tight one.
* Profile likelihood: the parameter held at values on either side of its estimate while everything else is
  refitted; the 95 % interval is where 2 (cost - cost_min) / s^2 crosses 3.84 (chi-square, 1 dof). A profile that
  stays below 3.84 on both sides over the whole range tried is flat.
* Verdict: "identified", or "not identifiable from these trials" with the reason: a near-singular Jacobian
  direction, a 95 % interval wider than the value itself, a flat profile, or the estimate at its bound.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

SINGULAR_RATIO = 1e-9
SINGULAR_COMPONENT = 0.2
CHI2_95 = 3.841458820694124  # chi-square, 1 degree of freedom, 95 %
Z_95 = 1.959963984540054


@dataclass
class ParameterUncertainty:
    name: str
    estimate: float  # SI
    start: float  # SI
    u: float  # fitted scaled value
    sigma_u: float  # Jacobian standard error of u (inf: not seen by the data)
    ci_jacobian: tuple[float, float]  # SI, 95 %
    ci_profile: tuple[float, float] | None = None
    profile: list[tuple[float, float]] = field(default_factory=list)  # (SI value, delta chi-square)
    at_bound: bool = False
    verdict: str = ""
    reason: str = ""

    @property
    def identified(self) -> bool:
        return self.verdict == "identified"


def parameter_information(J: sp.spmatrix, n_free: int) -> np.ndarray:
    """Fisher information (per unit residual variance) of the first ``n_free`` variables with the others
    eliminated: A - B C^-1 B^T of J^T J = [[A, B], [B^T, C]]."""
    J = sp.csc_matrix(J)
    Jp, Js = J[:, :n_free], J[:, n_free:]
    A = (Jp.T @ Jp).toarray()
    if Js.shape[1] == 0:
        return A
    B = (Jp.T @ Js).toarray()
    C = (Js.T @ Js).toarray()
    # C is the states' own information: regularise its null directions (if any) rather than invert them
    w, V = np.linalg.eigh(C)
    keep = w > w.max() * 1e-14
    Cinv_BT = V[:, keep] @ ((V[:, keep].T @ B.T) / w[keep, None])
    return A - B @ Cinv_BT


def jacobian_uncertainty(info: np.ndarray, s2: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict]]:
    """(standard errors of u, covariance, correlation, the near-singular directions) from the information."""
    n = info.shape[0]
    w, V = np.linalg.eigh(0.5 * (info + info.T))
    top = max(float(w.max()), 1e-300)
    singular = w <= top * SINGULAR_RATIO
    inv_w = np.where(singular, 0.0, 1.0 / np.where(singular, 1.0, w))
    cov = s2 * (V * inv_w) @ V.T
    sigma = np.sqrt(np.maximum(np.diag(cov), 0.0))
    directions = []
    for j in np.nonzero(singular)[0]:
        comps = V[:, j]
        blind = np.abs(comps) > SINGULAR_COMPONENT
        sigma[blind] = math.inf
        directions.append({"eigenvalue_ratio": float(max(w[j], 0.0) / top), "components": comps.tolist()})
    with np.errstate(invalid="ignore", divide="ignore"):
        d = np.sqrt(np.diag(cov))
        corr = cov / np.outer(d, d)
    for i in range(n):
        if not math.isfinite(sigma[i]):
            corr[i, :] = np.nan
            corr[:, i] = np.nan
        corr[i, i] = 1.0
    return sigma, cov, corr, directions


def profile_interval(points: list[tuple[float, float]], u_opt: float) -> tuple[float, float]:
    """(low, high) u where the profile's delta chi-square crosses CHI2_95 (inf where it never does)."""
    pts = sorted(points + [(u_opt, 0.0)])
    u = np.array([p[0] for p in pts])
    d = np.array([p[1] for p in pts])
    i0 = int(np.argmin(np.abs(u - u_opt)))
    lo, hi = -math.inf, math.inf
    for j in range(i0, 0, -1):
        if d[j - 1] >= CHI2_95 > d[j]:
            lo = float(np.interp(CHI2_95, [d[j], d[j - 1]], [u[j], u[j - 1]]))
            break
    for j in range(i0, u.size - 1):
        if d[j + 1] >= CHI2_95 > d[j]:
            hi = float(np.interp(CHI2_95, [d[j], d[j + 1]], [u[j], u[j + 1]]))
            break
    return lo, hi


def verdict(p: ParameterUncertainty, singular_reason: str | None) -> tuple[str, str]:
    """("identified" | "not identifiable from these trials", reason)."""
    lo, hi = p.ci_profile if p.ci_profile is not None else p.ci_jacobian
    width = hi - lo
    if singular_reason:
        return "not identifiable from these trials", singular_reason
    if p.at_bound:
        return "not identifiable from these trials", "the estimate is at its bound (the data push it out of range)"
    if p.ci_profile is not None and not (math.isfinite(p.ci_profile[0]) or math.isfinite(p.ci_profile[1])):
        return "not identifiable from these trials", (
            "flat profile: the cost changes by less than the 95 % threshold over the whole range tried"
        )
    if not math.isfinite(width) or width > abs(p.estimate):
        source = "profile" if p.ci_profile is not None else "Jacobian"
        return "not identifiable from these trials", (
            f"the 95 % interval ({source}) [{lo:.4g}, {hi:.4g}] is wider than the value {p.estimate:.4g}"
        )
    return "identified", f"95 % interval [{lo:.4g}, {hi:.4g}]"


ProfileFit = Callable[[int, float], float]  # (index of the free parameter, u held) -> cost of the refit
