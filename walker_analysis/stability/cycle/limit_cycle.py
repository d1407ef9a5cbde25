"""The periodic gait by Newton shooting on the heel-strike Poincare map, and its Floquet multipliers.

Section: the heel strike (the swing foot reaching the ramp in double support, 2.3.2), or a point of
interest of table 4.1 (``CycleSettings.section`` "poi1".."poi8", events E1..E4 of poi.py). A gait of the
symmetric walker is a fixed point of the one-step map with the legs relabelled, G = S o P, on the
canonical section state: leg 1 (index 0) the old stance leg, leg 2 (index 1) just striking, double
support on, x = 0. x is translation invariant (nothing depends on it), so Newton works on the other
nine states; the step's x advance gives the hip velocity.

The monodromy comes from the variational equations (:mod:`.variational`), not finite differences.
Multipliers below ~1e-10 of the largest are lost in a dense eigen-solve of the 10x10 product, so
their exponents come from a product QR of the step's factor matrices (:func:`.variational.product_qr_cycles`).
Exponents lambda = ln|mu| / T with T the step period (the one-step map's; a symmetric cycle's
two-step multipliers are the squares, so the exponents are the same).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from walker_sim import gait
from walker_sim import hc_integrator as integ
from walker_sim import hunt_crossley as hc
from walker_sim.params import WalkerParams

from .. import variational as var
from ..errors import WalkerStabilityError

N = hc.N_STATES
#: States Newton solves for: all but the translation-invariant x
REDUCED = slice(1, N)
#: Per-state scale of the Newton residual (m, rad, m/s, rad/s, m): a residual of 1 means "this far off"
STATE_SCALE = np.array([1.0, 1e-3, 1e-2, 1e-2, 1e-2, 1e-2, 1e-1, 1e-1, 1e-6, 1e-6])
#: Multipliers whose modulus is below this fraction of the largest come from the product QR
DENSE_EIGEN_FLOOR = 1e-10


class CycleError(WalkerStabilityError, RuntimeError):
    """No gait could be evaluated; ``status`` is a typed reason ("fell", "no_crossing", "timeout")."""

    def __init__(self, status: str, message: str):
        super().__init__(message)
        self.status = status


@dataclass(frozen=True)
class CycleSettings:
    smooth: bool = True  # smooth sign of (4.11)-(4.12): the Jacobian exists everywhere
    rtol: float = 1e-9  # Rodas4 relative tolerance of the shooting
    rtol_monodromy: float = 1e-11  # for the final evaluation: the Magnus factors' error follows the steps
    atol_scale: float = 1e-2  # times hc_integrator.default_atol
    max_step: float = 0.01  # s
    step_time_limit: float = 3.0  # simulated s for one step before "no heel strike"
    wall_time_limit: float = 60.0  # s for the whole search
    newton_tol: float = 1e-7  # on the scaled residual (STATE_SCALE)
    max_iterations: int = 25
    settle_steps: int = 3  # steps walked from the seed before Newton starts
    qr_cycles: int = 12  # product-QR passes over the cycle's factors
    qr_average: int = 4  # last passes averaged (complex pairs rotate between passes)
    section: str = "heel_strike"  # or "poi1".."poi8" (table 4.1 as poi.py reads it)


@dataclass
class StepMap:
    """One application of G = S o P from a canonical section state."""

    start: np.ndarray  # (10,) canonical section state (x = 0)
    end: np.ndarray  # (10,) G(start): next strike, legs relabelled, x = 0
    x_advance: float  # hip travel down the ramp over the step, m
    period: float  # s
    dG: np.ndarray | None  # (10, 10) Jacobian of G (section-projected)
    monodromy: np.ndarray | None  # (10, 10) S Phi(T): the flow's one-step monodromy
    omegas: np.ndarray | None  # (n, 10, 10) the step's Magnus exponents (factor matrices expm)
    trace_integral: float  # integral of tr J over the step
    end_double: bool = True  # support flag at the next crossing


def _new_ctrl(support: tuple[int, bool], h0: float = 1e-5) -> np.ndarray:
    ctrl = np.zeros(integ.CTRL_SIZE)
    ctrl[integ.CTRL_H] = h0
    ctrl[integ.CTRL_STANCE] = support[0]
    ctrl[integ.CTRL_DOUBLE] = 1.0 if support[1] else 0.0
    return ctrl


def _status_message(status: int, t: float) -> tuple[str, str]:
    if status == integ.STATUS_FELL:
        return "fell", "fell: the hip dropped below half the leg length or a leg passed 90 deg"
    if status == integ.STATUS_STEP_UNDERFLOW:
        return "solver", f"solver failure: step size underflow at t = {t:.6f} s"
    return "solver", f"solver failure: non-finite state at t = {t:.6f} s"


def section_code(name: str) -> int:
    """ "heel_strike" -> 0; "poi1".."poi8" -> event E1..E4 (POI k and k+4 share a section, 4.3/poi.py)."""
    if name == "heel_strike":
        return var.SECTION_HEEL_STRIKE
    if name.startswith("poi") and name[3:].isdigit() and 1 <= int(name[3:]) <= 8:
        return (int(name[3:]) - 1) % 4 + 1
    raise ValueError(f"section must be 'heel_strike' or 'poi1'..'poi8', got {name!r}")


def step_map(
    params: WalkerParams | np.ndarray,
    start: np.ndarray,
    settings: CycleSettings = CycleSettings(),
    with_variational: bool = True,
    max_omegas: int = 20000,
    double: bool | None = None,
) -> StepMap:
    """G = S o P from a canonical section state (leg 1 the stance leg; at the heel strike leg 2 striking).

    ``double``: the support flag at the section (heel strike: always double support; a POI: as found there).
    """
    p = params.as_array() if isinstance(params, WalkerParams) else np.asarray(params, dtype=float)
    code = section_code(settings.section)
    y = np.array(start, dtype=float)
    y[0] = 0.0
    support = (0, True if code == var.SECTION_HEEL_STRIKE else bool(double))
    f = hc.rhs(y, p, support[0], support[1], settings.smooth)
    ctrl = _new_ctrl(support)
    acc = np.zeros(var.ACC_SIZE)
    phi = np.eye(N)
    omegas = np.zeros((max_omegas if with_variational else 1, N, N))
    mode = var.MODE_PHI if with_variational else var.MODE_STATE
    status, struck = var.advance_variational(
        y,
        f,
        ctrl,
        acc,
        p,
        settings.smooth,
        settings.step_time_limit,
        settings.rtol,
        integ.default_atol(settings.atol_scale),
        settings.max_step,
        True,
        mode,
        phi,
        omegas,
        np.zeros(N),
        0.0,
        1,
        code,
        1,
    )
    t = float(ctrl[integ.CTRL_T])
    if status != integ.STATUS_OK:
        raise CycleError(*_status_message(status, t))
    if not struck:
        raise CycleError(
            "no_crossing", f"the section ({settings.section}) was never crossed within {settings.step_time_limit:g} s"
        )
    if int(ctrl[integ.CTRL_STANCE]) != 1:
        raise CycleError("no_crossing", "the heel strike came from the stance leg's foot (no step)")
    try:
        on, dP, dt = var.project_onto_section(y, f, phi, p, swing_leg=0, section=code)
    except ValueError as exc:
        raise CycleError("no_crossing", str(exc)) from exc
    S = np.eye(N)[var.LEG_SWAP]
    end = on[var.LEG_SWAP]
    x_adv = float(end[0])
    end[0] = 0.0
    n_om = int(acc[var.ACC_OMEGAS])
    if with_variational and n_om >= max_omegas:
        raise CycleError("solver", f"more than {max_omegas} integrator steps in one step")
    return StepMap(
        start=np.array(start, dtype=float),
        end=end,
        x_advance=x_adv,
        period=t + dt,
        dG=S @ dP if with_variational else None,
        monodromy=S @ phi if with_variational else None,
        omegas=omegas[:n_om].copy() if with_variational else None,
        trace_integral=float(acc[var.ACC_TRACE]),
        end_double=bool(ctrl[integ.CTRL_DOUBLE] > 0.5),
    )


def locate_section(
    params: WalkerParams,
    state: np.ndarray,
    support: tuple[int, bool] | None,
    settings: CycleSettings = CycleSettings(),
    steps: int = 1,
) -> tuple[np.ndarray, bool]:
    """Walk from any state to its ``steps``-th section crossing: (canonical section state, double support there).

    Raises CycleError "fell" (with the step count) or "no_crossing".
    """
    p = params.as_array()
    code = section_code(settings.section)
    y = np.array(state, dtype=float)
    sup = (int(hc.initial_stance(y)), False) if support is None else (int(support[0]), bool(support[1]))
    f = hc.rhs(y, p, sup[0], sup[1], settings.smooth)
    ctrl = _new_ctrl(sup)
    acc = np.zeros(var.ACC_SIZE)
    dummy = np.zeros((1, N, N))
    ignore = -1
    require = -1
    for k in range(steps):
        ctrl[integ.CTRL_T] = 0.0
        status, struck = var.advance_variational(
            y,
            f,
            ctrl,
            acc,
            p,
            settings.smooth,
            settings.step_time_limit,
            settings.rtol,
            integ.default_atol(settings.atol_scale),
            settings.max_step,
            True,
            var.MODE_STATE,
            np.eye(N),
            dummy,
            np.zeros(N),
            0.0,
            ignore,
            code,
            require,
        )
        if status != integ.STATUS_OK:
            st, msg = _status_message(status, float(ctrl[integ.CTRL_T]))
            raise CycleError(st, f"{msg} (fell at step {k + 1})" if st == "fell" else msg)
        if not struck:
            raise CycleError(
                "no_crossing",
                f"the section ({settings.section}) was never crossed within "
                f"{settings.step_time_limit:g} s (step {k + 1})",
            )
        ignore = 1 - int(ctrl[integ.CTRL_STANCE])  # that foot is still at the section
        require = 1 - int(ctrl[integ.CTRL_STANCE])  # the next POI crossing is a step later
    stance = int(ctrl[integ.CTRL_STANCE])
    try:
        on, _, _ = var.project_onto_section(y, f, np.eye(N), p, swing_leg=1 - stance, section=code)
    except ValueError as exc:
        raise CycleError("no_crossing", str(exc)) from exc
    if stance == 1:
        on = on[var.LEG_SWAP]
    on[0] = 0.0
    return on, bool(ctrl[integ.CTRL_DOUBLE] > 0.5)


def to_section(
    params: WalkerParams,
    state: np.ndarray,
    support: tuple[int, bool] | None,
    settings: CycleSettings = CycleSettings(),
    steps: int = 1,
) -> np.ndarray:
    """Walk from any state to its ``steps``-th section crossing and return it as a canonical section state."""
    return locate_section(params, state, support, settings, steps)[0]


def _scaled(r: np.ndarray) -> float:
    return float(np.max(np.abs(r / STATE_SCALE[REDUCED])))


@dataclass
class NewtonIterate:
    iteration: int
    residual: float  # max scaled |G(u) - u|
    step_scale: float  # line-search factor used


@dataclass
class LimitCycle:
    params_name: str
    smooth: bool
    fixed_point: np.ndarray  # (10,) canonical section state, x = 0
    period: float  # step period T, s
    step_length: float  # (3.3), m
    hip_velocity: float  # x advance / T, m/s
    lead_angle: float  # rad, at the strike
    trail_angle: float  # rad
    poincare_multipliers: np.ndarray  # eig(dG), complex, by decreasing modulus (one ~0: the flow direction)
    floquet_multipliers: np.ndarray  # eig(S Phi(T)) resolved by the dense solve (NaN where lost)
    floquet_exponents: np.ndarray  # (10,) 1/s, dense where resolved, product QR below
    exponents_qr: np.ndarray  # (10,) 1/s, product QR for every mode
    trace_mean: float  # time average of tr J over the cycle, 1/s
    newton: list[NewtonIterate]
    residual: float
    wall_time: float  # s
    monodromy: np.ndarray | None = field(repr=False, default=None)
    dG: np.ndarray | None = field(repr=False, default=None)
    section: str = "heel_strike"
    double_support_at_section: bool = True

    @property
    def stable(self) -> bool:
        """All nontrivial multipliers of the Poincare map inside the unit circle (x's 1 excluded)."""
        return bool(np.max(np.abs(nontrivial_multipliers(self.poincare_multipliers))) < 1.0)

    def to_dict(self) -> dict[str, Any]:
        def cplx(values: np.ndarray) -> list[list[float]]:
            return [[float(v.real), float(v.imag)] for v in values]

        return {
            "params": self.params_name,
            "smooth_sign": self.smooth,
            "fixed_point": self.fixed_point.tolist(),
            "state_names": [
                "x_hip",
                "y_hip",
                "theta1",
                "theta2",
                "x_hip_dot",
                "y_hip_dot",
                "theta1_dot",
                "theta2_dot",
                "z1",
                "z2",
            ],
            "section": self.section,
            "double_support_at_section": self.double_support_at_section,
            "section_convention": "leg 1 in stance (at the heel strike: leg 2 striking), legs relabelled each step",
            "step_period_s": self.period,
            "step_length_m": self.step_length,
            "hip_velocity_m_s": self.hip_velocity,
            "lead_angle_rad": self.lead_angle,
            "trail_angle_rad": self.trail_angle,
            "stable": self.stable,
            "max_nontrivial_multiplier_abs": float(np.max(np.abs(nontrivial_multipliers(self.poincare_multipliers)))),
            "poincare_multipliers_re_im": cplx(self.poincare_multipliers),
            "floquet_multipliers_re_im": cplx(self.floquet_multipliers),
            "floquet_exponents_per_s": self.floquet_exponents.tolist(),
            "exponents_product_qr_per_s": self.exponents_qr.tolist(),
            "exponent_sum_per_s": float(np.sum(self.floquet_exponents)),
            "trace_mean_per_s": self.trace_mean,
            "newton": [asdict(it) for it in self.newton],
            "residual": self.residual,
            "wall_time_s": self.wall_time,
        }


@dataclass
class CycleOutcome:
    """Typed result of a search: ``cycle`` when found, else ``status`` + a clear ``message``."""

    status: str  # "converged" | "fell" | "no_crossing" | "diverged" | "timeout" | "solver"
    message: str
    cycle: LimitCycle | None = None

    @property
    def found(self) -> bool:
        return self.cycle is not None


def nontrivial_multipliers(poincare_multipliers: np.ndarray) -> np.ndarray:
    """Drop the x translation's multiplier 1 and the flow direction's 0 (the two closest to them)."""
    mu = np.asarray(poincare_multipliers)
    keep = np.ones(mu.size, dtype=bool)
    keep[int(np.argmin(np.abs(mu - 1.0)))] = False
    rest = np.where(keep)[0]
    keep[rest[int(np.argmin(np.abs(mu[rest])))]] = False
    return mu[keep]


def product_qr_exponents(
    omegas: np.ndarray, period: float, cycles: int = 12, average: int = 4, permutation: np.ndarray = var.LEG_SWAP
) -> np.ndarray:
    """All ten exponents (1/s) of the one-step monodromy (factors, then the leg relabelling
    ``permutation``) from a product QR, descending.

    Complex pairs (two columns rotating into each other between passes) get the mean of the pair.
    """
    logs = np.zeros((cycles, N))
    var.product_qr_cycles(omegas, omegas.shape[0], np.asarray(permutation, dtype=np.int64), np.eye(N), cycles, logs)
    tail = logs[-average:] / period
    lam = tail.mean(axis=0)
    spread = tail.std(axis=0)
    i = 0
    while i < N - 1:
        pair = tail[:, i] + tail[:, i + 1]
        # a pair rotates: each column's log swings by O(1) of its value, their sum does not
        if spread[i] > 1e-2 * (1.0 + abs(lam[i])) and pair.std() < 0.1 * spread[i]:
            lam[i] = lam[i + 1] = 0.5 * pair.mean()
            i += 2
        else:
            i += 1
    return lam


def floquet_exponents(
    monodromy: np.ndarray, omegas: np.ndarray, period: float, settings: CycleSettings = CycleSettings()
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(dense multipliers with NaN where lost, combined exponents, product-QR exponents), descending."""
    mu = np.linalg.eigvals(monodromy)
    mu = mu[np.argsort(-np.abs(mu))]
    qr = product_qr_exponents(omegas, period, settings.qr_cycles, settings.qr_average)
    resolved = np.abs(mu) > DENSE_EIGEN_FLOOR * np.abs(mu[0])
    lam = qr.copy()
    lam[resolved] = np.log(np.abs(mu[resolved])) / period
    mu_out = mu.astype(complex)
    mu_out[~resolved] = np.nan
    return mu_out, lam, qr


def find_limit_cycle(
    params: WalkerParams,
    state: np.ndarray,
    support: tuple[int, bool] | None = None,
    settings: CycleSettings = CycleSettings(),
    *,
    on_section: bool = False,
    progress: Callable[[str], None] | None = None,
) -> CycleOutcome:
    """Newton shooting for the gait near ``state``; never raises for a bad state (typed outcome).

    ``state`` is any state of the proposed model with its support (default: the leading leg in single
    support); unless ``on_section`` it first walks ``settings.settle_steps`` steps to a heel strike.
    """
    start_wall = time.perf_counter()
    say = progress or (lambda msg: None)
    history: list[NewtonIterate] = []
    try:
        section_code(settings.section)
        if on_section:
            u = np.array(state, dtype=float)
            double = bool(support[1]) if support is not None else settings.section == "heel_strike"
        else:
            u, double = locate_section(
                params, np.asarray(state, float), support, settings, max(1, settings.settle_steps)
            )
        m = step_map(params, u, settings, double=double)
        r = m.end[REDUCED] - u[REDUCED]
        res = _scaled(r)
        history.append(NewtonIterate(0, res, 1.0))
        say(f"newton 0: residual {res:.3e}")
        growth = 0
        for it in range(1, settings.max_iterations + 1):
            if res < settings.newton_tol:
                break
            if time.perf_counter() - start_wall > settings.wall_time_limit:
                return CycleOutcome(
                    "timeout",
                    f"no gait found near this state: wall-time limit of "
                    f"{settings.wall_time_limit:g} s reached (residual {res:.2e})",
                )
            assert m.dG is not None  # step_map with_variational
            A = m.dG[REDUCED, REDUCED] - np.eye(N - 1)
            delta = np.linalg.lstsq(A, -r, rcond=None)[0]
            scale = 1.0
            for _ in range(6):
                trial = u.copy()
                trial[REDUCED] += scale * delta
                try:
                    mt = step_map(params, trial, settings, double=m.end_double)
                    rt = mt.end[REDUCED] - trial[REDUCED]
                    if _scaled(rt) < res or scale < 0.05:
                        break
                except CycleError:
                    mt = None
                scale *= 0.5
            if mt is None:
                return CycleOutcome("diverged", "no gait found near this state: every Newton step led to a fall")
            growth = growth + 1 if _scaled(rt) >= res else 0
            u, m, r, res = trial, mt, rt, _scaled(rt)
            history.append(NewtonIterate(it, res, scale))
            say(f"newton {it}: residual {res:.3e} (step x{scale:g})")
            if growth >= 3 or not math.isfinite(res):
                return CycleOutcome(
                    "diverged",
                    f"no gait found near this state: the Newton iteration diverged "
                    f"(residual {res:.2e} after {it} iterations)",
                )
        if res >= settings.newton_tol:
            return CycleOutcome(
                "diverged",
                f"no gait found near this state: residual {res:.2e} after {settings.max_iterations} Newton iterations",
            )
    except CycleError as exc:
        msg = str(exc) if exc.status != "fell" else f"no gait found near this state: {exc}"
        return CycleOutcome(exc.status, msg)
    except ValueError as exc:
        return CycleOutcome("invalid", str(exc))
    # evaluate the cycle at the converged point, with the tighter tolerance for the monodromy
    # (at rtol 1e-9 the flow direction's multiplier is 1.002, at 1e-11 1.0002)
    try:
        m = step_map(params, u, dataclasses.replace(settings, rtol=settings.rtol_monodromy), double=m.end_double)
    except CycleError as exc:
        return CycleOutcome(exc.status, f"the converged gait failed to re-evaluate: {exc}")
    assert m.dG is not None and m.monodromy is not None and m.omegas is not None  # step_map with_variational
    mu_p = np.linalg.eigvals(m.dG)
    mu_p = mu_p[np.argsort(-np.abs(mu_p))]
    mu_f, lam, lam_qr = floquet_exponents(m.monodromy, m.omegas, m.period, settings)
    fp = m.end.copy()
    strike = fp
    if settings.section != "heel_strike":  # the step measures (3.1)-(3.3) are taken at the heel strike
        try:
            strike = locate_section(
                params, fp, (0, m.end_double), dataclasses.replace(settings, section="heel_strike"), steps=1
            )[0]
        except CycleError as exc:
            return CycleOutcome(exc.status, f"the converged gait has no heel strike: {exc}")
    lead, trail = float(strike[3]), float(strike[2])
    length = float(gait.step_length(lead, trail, params.leg_length, params.foot_radius, params.foot_offset))
    cycle = LimitCycle(
        params_name=params.name,
        smooth=settings.smooth,
        fixed_point=fp,
        period=m.period,
        step_length=length,
        hip_velocity=m.x_advance / m.period,
        lead_angle=lead,
        trail_angle=trail,
        poincare_multipliers=mu_p,
        floquet_multipliers=mu_f,
        floquet_exponents=lam,
        exponents_qr=lam_qr,
        trace_mean=m.trace_integral / m.period,
        newton=history,
        residual=res,
        wall_time=time.perf_counter() - start_wall,
        monodromy=m.monodromy,
        dG=m.dG,
        section=settings.section,
        double_support_at_section=m.end_double,
    )
    return CycleOutcome("converged", f"gait found: period {m.period:.5f} s, residual {res:.1e}", cycle)
