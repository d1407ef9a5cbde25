"""The model-based reference: Floquet multipliers from the finite-difference Jacobian of the proposed model's
heel-strike Poincare map."""

from __future__ import annotations

import numpy as np

from walker_sim import hunt_crossley as hc
from walker_sim.params import WalkerParams
from walker_sim.simulation import Simulator

from .trial import MeasuredTrialError


def heel_strike_map(
    params: WalkerParams, state: np.ndarray, support: tuple[int, bool], rtol: float = 1e-9
) -> np.ndarray:
    """One step of the proposed model's heel-strike Poincare map: the next heel-strike state (x reset to 0)."""
    sim = Simulator(params, "hunt_crossley", state, initial_support=support, rtol=rtol)
    t = 0.0
    while not sim.heel_strikes and sim.fell is None and t < 3.0:
        t += 0.5
        sim.advance(t)
    if not sim.heel_strikes:
        raise MeasuredTrialError(f"no heel strike from the perturbed state: {sim.fell}")
    q = sim.heel_strikes[0].sample[1:11].copy()
    q[0] = 0.0
    return q


def _mirror(q: np.ndarray) -> np.ndarray:
    # the symmetric walker: swap the legs (angles, rates, bristles) to compare consecutive steps
    m = q.copy()
    m[[2, 3]], m[[6, 7]], m[[8, 9]] = q[[3, 2]], q[[7, 6]], q[[9, 8]]
    return m


def _foot_depth(params: WalkerParams, theta: float) -> float:
    # c_y of (2.14): depth of a foot's lowest point below the hip
    return float(hc.foot_geometry(params.as_array(), float(theta))[1])


def model_floquet_multipliers(
    params: WalkerParams, state: np.ndarray, support: tuple[int, bool], relative_step: float = 1e-4
) -> np.ndarray:
    """Floquet multipliers of the gait from the central-difference Jacobian of the heel-strike map.

    ``state`` is a heel-strike state on the gait (Simulator.handoff: the striking foot just touches). The map
    is taken on the heel-strike surface: coordinates u = (theta1, theta2, x', y', theta1', theta2'), with the
    hip height y set so that the striking foot keeps its contact height (perturbing y alone would lift the
    foot off the surface and make it strike again at once). The image is mirrored (legs swapped) so that
    consecutive steps are compared in the same leg order; the bristle states z relax within ms and are left.
    Returns the 6 eigenvalues sorted by decreasing modulus.
    """
    base = np.array(state, dtype=float)
    lead = 1 - int(support[0])
    height = base[1] - _foot_depth(params, base[2 + lead])  # contact height of the striking foot, m

    def on_surface(u: np.ndarray) -> np.ndarray:
        q = base.copy()
        q[2:8] = u
        q[1] = height + _foot_depth(params, q[2 + lead])
        return q

    u0 = base[2:8]
    scale = np.maximum(np.abs(u0), [1e-2, 1e-2, 1e-2, 1e-2, 1e-1, 1e-1])
    J = np.zeros((6, 6))
    for j in range(6):
        h = relative_step * scale[j]
        du = np.zeros(6)
        du[j] = h
        fp = _mirror(heel_strike_map(params, on_surface(u0 + du), support))
        fm = _mirror(heel_strike_map(params, on_surface(u0 - du), support))
        J[:, j] = (fp[2:8] - fm[2:8]) / (2 * h)
    eig = np.linalg.eigvals(J)
    return eig[np.argsort(-np.abs(eig))]
