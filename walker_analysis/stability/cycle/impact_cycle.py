"""The impact model's gait (thesis 2.4) as a fixed point of its 3-dimensional Poincare map and its multipliers
(its natural continuation in one parameter: :mod:`walker_analysis.stability.continuation.impact`).

Section: just after the heel strike, z = [theta_st, theta_st_dot, theta_sw_dot] (rad, rad/s) with the legs
relabelled (2.56): theta_st is the new stance (leading) leg; theta_sw is fixed by both feet touching the
ramp (:func:`walker_sim.impact_model.contact_partner_angle`; -theta_st for delta = 0). The map P is one
swing phase (2.45) to the next heel strike (2.3.2's alpha_0 rule) and the impact map (2.55) of the chosen
variant. A gait is a fixed point z* = P(z*), found by Newton's method; its multipliers are the eigenvalues
of dP/dz at z*, by central finite differences (step ``fd_step`` on a swing integrated to rtol 1e-12: the
Jacobian is good to ~1e-6). The impact model has no flow-direction or translation multipliers to drop
(time and the hip's x are not in z), so all three count for stability.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from walker_sim import gait
from walker_sim import impact_model as im
from walker_sim.params import ParameterError, WalkerParams

#: Names of the section coordinates
SECTION_NAMES = ("theta_st", "theta_st_dot", "theta_sw_dot")


@dataclass(frozen=True)
class ImpactCycleSettings:
    variant: str = "thesis"  # impact map (walker_sim.impact_model.IMPACT_VARIANTS)
    rtol: float = 1e-12  # DOP853 relative tolerance of the swing phase
    step_time_limit: float = 3.0  # simulated s for one swing before "no heel strike"
    fd_step: float = 1e-6  # central-difference step on z (rad, rad/s)
    newton_tol: float = 1e-10  # on max |P(z) - z| (rad, rad/s)
    max_iterations: int = 30
    settle_steps: int = 1  # heel strikes walked from a seed state before Newton
    wall_time_limit: float = 60.0  # s for one search


@dataclass
class ImpactStep:
    """One application of P from a section state."""

    start: np.ndarray  # (3,) z
    end: np.ndarray  # (3,) P(z)
    pre_impact: np.ndarray  # (4,) [theta_st, theta_sw, theta_st_dot, theta_sw_dot] at the strike
    period: float  # s


@dataclass
class ImpactLimitCycle:
    params_name: str
    variant: str
    fixed_point: np.ndarray  # (3,) z*
    period: float  # step period T, s
    step_length: float  # (3.3) at the strike, m
    hip_velocity: float  # (3.4), m/s
    lead_angle: float  # rad, the striking leg at the strike
    trail_angle: float  # rad
    multipliers: np.ndarray  # (3,) eig(dP/dz), complex, by decreasing modulus
    jacobian: np.ndarray  # (3, 3) dP/dz at z*
    newton: list[tuple[int, float]]  # (iteration, max |P(z) - z|)
    residual: float
    wall_time: float  # s

    @property
    def max_multiplier(self) -> float:
        return float(np.max(np.abs(self.multipliers)))

    @property
    def stable(self) -> bool:
        return self.max_multiplier < 1.0

    @property
    def exponents(self) -> np.ndarray:
        """ln|mu| / T, 1/s, by decreasing modulus."""
        return np.log(np.abs(self.multipliers)) / self.period

    def to_dict(self) -> dict[str, Any]:
        return {
            "model": "impact",
            "impact_variant": self.variant,
            "params": self.params_name,
            "section": "post-impact (legs relabelled, both feet on the ramp)",
            "state_names": list(SECTION_NAMES),
            "fixed_point": self.fixed_point.tolist(),
            "step_period_s": self.period,
            "step_length_m": self.step_length,
            "hip_velocity_m_s": self.hip_velocity,
            "lead_angle_rad": self.lead_angle,
            "trail_angle_rad": self.trail_angle,
            "stable": self.stable,
            "poincare_multipliers_re_im": [[float(v.real), float(v.imag)] for v in self.multipliers],
            "max_abs_multiplier": self.max_multiplier,
            "exponents_per_s": self.exponents.tolist(),
            "jacobian": self.jacobian.tolist(),
            "jacobian_method": "central finite differences",
            "newton": [{"iteration": k, "residual": r} for k, r in self.newton],
            "residual": self.residual,
            "wall_time_s": self.wall_time,
        }


@dataclass
class ImpactCycleOutcome:
    """Typed result: ``cycle`` when found, else ``status`` ("fell", "no_heel_strike", "diverged", "timeout",
    "solver") and a clear ``message``."""

    status: str
    message: str
    cycle: ImpactLimitCycle | None = None

    @property
    def found(self) -> bool:
        return self.cycle is not None


def full_state(params: WalkerParams, z: np.ndarray) -> np.ndarray:
    """[theta_st, theta_sw, theta_st_dot, theta_sw_dot] of a section state z (both feet on the ramp)."""
    p = params.as_array()
    return np.array([z[0], im.contact_partner_angle(float(z[0]), p), z[1], z[2]])


def section_of(x: np.ndarray) -> np.ndarray:
    """z of a post-impact state x."""
    return np.array([x[0], x[2], x[3]], dtype=float)


def _checked_variant(variant: str) -> str:
    if variant not in im.IMPACT_VARIANTS:
        raise ParameterError("impact_variant", f"must be one of {', '.join(im.IMPACT_VARIANTS)}, got {variant!r}")
    return variant


def _strike(params: WalkerParams, x: np.ndarray, settings: ImpactCycleSettings) -> tuple[float, np.ndarray, np.ndarray]:
    """(period, pre-impact state, post-impact state) of the swing from any 4-state x."""
    p = params.as_array()
    t, pre = im.swing_to_heel_strike(
        x, p, params.min_inner_leg_angle, rtol=settings.rtol, t_max=settings.step_time_limit
    )
    post = im.IMPACT_MAPS[_checked_variant(settings.variant)](pre, p)
    if not np.all(np.isfinite(post)):
        raise im.NoHeelStrike("solver", "non-finite post-impact state")
    return t, pre, post


def poincare_map(
    params: WalkerParams, z: np.ndarray, settings: ImpactCycleSettings = ImpactCycleSettings()
) -> ImpactStep:
    """P(z): one swing and heel strike from the section state z. Raises walker_sim.impact_model.NoHeelStrike."""
    z = np.asarray(z, dtype=float)
    t, pre, post = _strike(params, full_state(params, z), settings)
    return ImpactStep(z.copy(), section_of(post), pre, t)


def map_jacobian(
    params: WalkerParams, z: np.ndarray, settings: ImpactCycleSettings = ImpactCycleSettings()
) -> np.ndarray:
    """dP/dz (3x3) by central differences."""
    h = settings.fd_step
    jac = np.zeros((3, 3))
    for j in range(3):
        dz = np.zeros(3)
        dz[j] = h
        jac[:, j] = (poincare_map(params, z + dz, settings).end - poincare_map(params, z - dz, settings).end) / (2 * h)
    return jac


def to_section(
    params: WalkerParams, state: np.ndarray, settings: ImpactCycleSettings = ImpactCycleSettings(), steps: int = 1
) -> np.ndarray:
    """Walk from any impact-model state [theta_st, theta_sw, theta_st_dot, theta_sw_dot] to its ``steps``-th
    heel strike and return the post-impact section state. Raises NoHeelStrike (with the step number)."""
    x = np.asarray(state, dtype=float)
    for k in range(max(1, steps)):
        try:
            x = _strike(params, x, settings)[2]
        except im.NoHeelStrike as exc:
            raise im.NoHeelStrike(exc.status, f"{exc} (step {k + 1})") from None
    return section_of(x)


def step_measures(params: WalkerParams, step: ImpactStep) -> tuple[float, float, float, float]:
    """(step length (3.3) [m], hip velocity (3.4) [m/s], lead, trail angle [rad]) of one step of P."""
    lead, trail = float(step.pre_impact[1]), float(step.pre_impact[0])
    l, rho, d = params.leg_length, params.foot_radius, params.foot_offset
    length = float(gait.step_length(lead, trail, l, rho, d))
    # the stance leg rolls from its angle at the step's first strike (z[0]) to the next strike
    velocity = float(gait.hip_velocity_rolling(step.start[0], trail, step.period, l, rho, d))
    return length, velocity, lead, trail


def find_impact_cycle(
    params: WalkerParams,
    state: np.ndarray,
    settings: ImpactCycleSettings = ImpactCycleSettings(),
    *,
    on_section: bool = False,
    progress: Callable[[str], None] | None = None,
) -> ImpactCycleOutcome:
    """Newton's method for the gait near ``state``; never raises for a bad state (typed outcome).

    ``state``: a 4-state of the impact model (walked ``settings.settle_steps`` heel strikes to the section)
    or, with ``on_section``, a section state z (3 values).
    """
    start_wall = time.perf_counter()
    say = progress or (lambda msg: None)
    try:
        _checked_variant(settings.variant)
        z = (
            np.asarray(state, dtype=float).copy()
            if on_section
            else to_section(params, state, settings, settings.settle_steps)
        )
        history: list[tuple[int, float]] = []
        res = math.inf
        for it in range(settings.max_iterations + 1):
            step = poincare_map(params, z, settings)
            r = step.end - z
            res = float(np.max(np.abs(r)))
            history.append((it, res))
            say(f"newton {it}: residual {res:.3e}")
            if not math.isfinite(res):
                return ImpactCycleOutcome("diverged", "no gait found near this state: non-finite residual")
            if res < settings.newton_tol:
                break
            if it == settings.max_iterations:
                return ImpactCycleOutcome(
                    "diverged",
                    f"no gait found near this state: residual {res:.2e} after "
                    f"{settings.max_iterations} Newton iterations",
                )
            if time.perf_counter() - start_wall > settings.wall_time_limit:
                return ImpactCycleOutcome(
                    "timeout",
                    f"no gait found near this state: wall-time limit of "
                    f"{settings.wall_time_limit:g} s reached (residual {res:.2e})",
                )
            jac = map_jacobian(params, z, settings)
            delta = np.linalg.lstsq(jac - np.eye(3), -r, rcond=None)[0]
            # damped step: halve while the trial falls or does not reduce the residual
            scale = 1.0
            for _ in range(8):
                try:
                    trial = poincare_map(params, z + scale * delta, settings)
                    if np.max(np.abs(trial.end - trial.start)) < res or scale < 0.02:
                        break
                except im.NoHeelStrike:
                    pass
                scale *= 0.5
            z = z + scale * delta
        jac = map_jacobian(params, z, settings)
    except im.NoHeelStrike as exc:
        return ImpactCycleOutcome(exc.status, f"no gait found near this state: {exc}")
    except ValueError as exc:  # ParameterError, a section state the contact cannot satisfy
        return ImpactCycleOutcome("invalid", str(exc))
    mu = np.linalg.eigvals(jac)
    mu = mu[np.argsort(-np.abs(mu))]
    length, velocity, lead, trail = step_measures(params, step)
    cycle = ImpactLimitCycle(
        params.name,
        settings.variant,
        z,
        step.period,
        length,
        velocity,
        lead,
        trail,
        mu,
        jac,
        history,
        res,
        time.perf_counter() - start_wall,
    )
    return ImpactCycleOutcome("converged", f"gait found: period {step.period:.5f} s, residual {res:.1e}", cycle)
