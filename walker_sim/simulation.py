"""Running the walker models: a stepping :class:`Simulator` (used by the ROS node) and :func:`simulate`.

Both models produce the same outputs: samples of the physical legs' kinematics and the ground truth
of every step (:class:`walker_sim.gait.StepRecord`). A sample row is :data:`SAMPLE_COLUMNS`.
A walker that falls ends the run with ``fell`` set to a reason string, never with an exception.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, cast

import numpy as np

from . import gait
from . import hc_integrator as integ
from . import hunt_crossley as hc
from . import impact_model as im
from .params import ParameterError, WalkerParams, check_model_state
from .samples import SAMPLE_COLUMNS, SAMPLE_WIDTH, HeelStrike

__all__ = [
    "MODELS",
    "SAMPLE_COLUMNS",
    "SAMPLE_WIDTH",
    "HeelStrike",
    "Advance",
    "SimulationResult",
    "Simulator",
    "simulate",
]

from .names import MODELS  # noqa: E402  (the CLIs read it without numba)


@dataclass
class Advance:
    """What one :meth:`Simulator.advance` call produced."""

    samples: np.ndarray  # (n, SAMPLE_WIDTH)
    steps: list[gait.StepRecord]
    heel_strikes: list[HeelStrike]
    fell: str | None


@dataclass
class SimulationResult:
    model: str
    params: WalkerParams
    initial_state: np.ndarray
    duration: float  # simulated time actually covered, s
    steps: list[gait.StepRecord]
    fell: str | None
    samples: np.ndarray | None = None  # when a sample rate was asked for
    heel_strikes: list[HeelStrike] = field(default_factory=list)
    impact_variant: str | None = None
    integrator_steps: int = 0
    wall_time: float = 0.0

    def to_dict(self, with_state: bool = False) -> dict[str, Any]:
        return {
            "model": self.model,
            "params": self.params.name,
            "impact_variant": self.impact_variant,
            "duration": self.duration,
            "fell": self.fell,
            "steps": [s.to_dict(with_state) for s in self.steps],
        }


# ---------------------------------------------------------------------------------------------
class Stepper(Protocol):
    """What the :class:`Simulator` asks of a model's integrator (one per model: :data:`STEPPERS`)."""

    @property
    def time(self) -> float: ...

    @property
    def integrator_steps(self) -> int: ...

    def advance(self, t_target: float, sample_times: np.ndarray) -> tuple[np.ndarray, list[HeelStrike], str | None]:
        """Integrate to ``t_target`` s: SAMPLE_COLUMNS rows at ``sample_times``, the heel strikes, the fall."""

    def sample_now(self) -> np.ndarray: ...

    def forces(self, sample: np.ndarray) -> tuple[float, float, float, float]: ...


@dataclass(frozen=True)
class StepperOptions:
    """The integration settings of a :class:`Simulator`, as each model's stepper takes them."""

    impact_variant: str = "thesis"
    smooth: bool = False
    rtol: float | None = None  # None: the model's default
    atol_scale: float = 1.0
    max_step: float = 0.01
    integrator: str = "fast"  # "fast" (compiled) or "reference" (scipy BDF, proposed model only)
    initial_support: tuple[int, bool] | None = None


class _HuntCrossleyStepper:
    """The proposed model on the compiled Rodas4 integrator."""

    def __init__(
        self,
        params: WalkerParams,
        state: np.ndarray,
        smooth: bool,
        rtol: float,
        atol_scale: float,
        max_step: float,
        support: tuple[int, bool] | None = None,
    ):
        self.p = params.as_array()
        self.y = np.array(state, dtype=np.float64)
        self.smooth = bool(smooth)
        self.rtol = float(rtol)
        self.atol = integ.default_atol(atol_scale)
        self.max_step = float(max_step)
        self.ctrl = np.zeros(integ.CTRL_SIZE)
        self.ctrl[integ.CTRL_H] = 1e-5
        stance, double = (
            (int(hc.initial_stance(self.y)), False) if support is None else (int(support[0]), bool(support[1]))
        )
        self.ctrl[integ.CTRL_STANCE] = stance
        self.ctrl[integ.CTRL_DOUBLE] = 1.0 if double else 0.0
        self.f = hc.rhs(self.y, self.p, stance, double, self.smooth)
        self._events = np.zeros((64, integ.EV_SIZE))

    @property
    def time(self) -> float:
        return float(self.ctrl[integ.CTRL_T])

    @property
    def integrator_steps(self) -> int:
        return int(self.ctrl[integ.CTRL_NSTEPS])

    def advance(self, t_target: float, sample_times: np.ndarray) -> tuple[np.ndarray, list[HeelStrike], str | None]:
        samples = np.zeros((sample_times.size, SAMPLE_WIDTH))
        strikes: list[HeelStrike] = []
        written = 0
        fell = None
        while True:
            status, n_samples, n_events = integ.advance(
                self.y,
                self.f,
                self.ctrl,
                self.p,
                self.smooth,
                t_target,
                self.rtol,
                self.atol,
                self.max_step,
                sample_times[written:],
                samples[written:],
                self._events,
                self._events.shape[0],
            )
            written += n_samples
            for row in self._events[:n_events]:
                leg = int(row[integ.EV_LEG])
                sample = np.concatenate(([row[integ.EV_TIME]], row[integ.EV_STATE :], [leg, 1.0]))
                strikes.append(HeelStrike(float(row[integ.EV_TIME]), leg, sample))
            fell = self._fell_message(status)
            if fell is not None or self.time >= t_target:
                break
        return samples[:written], strikes, fell

    def _fell_message(self, status: int) -> str | None:
        if status == integ.STATUS_FELL:
            return "fell: the hip dropped below half the leg length or a leg passed 90 deg"
        if status == integ.STATUS_STEP_UNDERFLOW:
            return f"solver failure: step size underflow at t = {self.time:.6f} s"
        if status == integ.STATUS_NOT_FINITE:
            return f"solver failure: non-finite state at t = {self.time:.6f} s"
        return None

    def advance_to_section(
        self, t_target: float, section: int, last_strike: float
    ) -> tuple[np.ndarray | None, float, str | None]:
        """To the next crossing of POI event ``section``'s Poincare section (or t_target, or a fall): (its
        SAMPLE_COLUMNS row or None, the time of the last heel strike, the fall's reason or None)."""
        row = np.zeros(integ.SECTION_ROW_SIZE)
        strike = np.array([last_strike])
        status, found = integ.advance_to_section(
            self.y,
            self.f,
            self.ctrl,
            self.p,
            self.smooth,
            t_target,
            self.rtol,
            self.atol,
            self.max_step,
            int(section),
            row,
            strike,
        )
        return (row if found else None), float(strike[0]), self._fell_message(status)

    def sample_now(self) -> np.ndarray:
        return np.concatenate(([self.time], self.y, [self.ctrl[integ.CTRL_STANCE], self.ctrl[integ.CTRL_DOUBLE]]))

    def forces(self, sample: np.ndarray) -> tuple[float, float, float, float]:
        return hc.contact_forces(sample[1:11], self.p, int(sample[11]), bool(sample[12] > 0.5), self.smooth)


class _ImpactStepper:
    """The impact model: swing phases integrated with DOP853, heel strikes located as events."""

    def __init__(self, params: WalkerParams, state: np.ndarray, variant: str, rtol: float):
        if variant not in im.IMPACT_VARIANTS:
            raise ParameterError("impact_variant", f"must be one of {', '.join(im.IMPACT_VARIANTS)}, got {variant!r}")
        self.params = params
        self.p = params.as_array()
        self.x = np.array(state, dtype=np.float64)
        self.variant = variant
        self.rtol = float(rtol)
        self.t = 0.0
        self.stance = 0  # physical leg of x[0]: leg 1 starts as the stance leg
        # the stance foot rolls: its contact point is at roll_origin - rho theta_st (hip starts at x = 0)
        self.roll_origin = (
            float(gait.foot_contact_offset(self.x[0], params.leg_length, params.foot_radius, params.foot_offset))
            + params.foot_radius * self.x[0]
        )
        self.steps = 0
        self._map = im.IMPACT_MAPS[variant]

    @property
    def time(self) -> float:
        return self.t

    @property
    def integrator_steps(self) -> int:
        return self.steps

    def _to_sample(self, t: float, x: np.ndarray, stance: int, roll_origin: float) -> np.ndarray:
        p = self.p
        cx, cy = hc.foot_geometry(p, x[0])
        contact_x = roll_origin - self.params.foot_radius * x[0]
        th = np.empty(2)
        om = np.empty(2)
        th[stance], th[1 - stance] = x[0], x[1]
        om[stance], om[1 - stance] = x[2], x[3]
        return np.array(
            [t, contact_x - cx, cy, th[0], th[1], -x[2] * cy, -x[2] * cx, om[0], om[1], 0.0, 0.0, stance, 0.0]
        )

    def sample_now(self) -> np.ndarray:
        return self._to_sample(self.t, self.x, self.stance, self.roll_origin)

    def forces(self, sample: np.ndarray) -> tuple[float, float, float, float]:
        return (math.nan, math.nan, math.nan, math.nan)

    def advance(self, t_target: float, sample_times: np.ndarray) -> tuple[np.ndarray, list[HeelStrike], str | None]:
        from scipy.integrate import solve_ivp  # here: scipy.integrate costs 0.5 s at import, the fast path none

        p = self.p
        alpha0 = self.params.min_inner_leg_angle
        rows: list[np.ndarray] = []
        strikes: list[HeelStrike] = []
        i_sample = 0
        while i_sample < sample_times.size and sample_times[i_sample] <= self.t:
            rows.append(self._to_sample(sample_times[i_sample], self.x, self.stance, self.roll_origin))
            i_sample += 1

        def fun(t: float, x: np.ndarray) -> np.ndarray:
            return im.rhs(x, p)

        def touchdown(t: float, x: np.ndarray) -> float:
            return im.swing_foot_height(x, p)

        touchdown.terminal = True  # type: ignore[attr-defined]  # solve_ivp reads it off the function
        touchdown.direction = -1.0  # type: ignore[attr-defined]  # solve_ivp reads it off the function

        def fall(t: float, x: np.ndarray) -> float:
            return 0.5 * math.pi - abs(x[0])

        fall.terminal = True  # type: ignore[attr-defined]  # solve_ivp reads it off the function

        fell = None
        guard = 0
        while self.t < t_target and fell is None:
            guard += 1
            sol = solve_ivp(
                fun,
                (self.t, t_target),
                self.x,
                method="DOP853",
                rtol=self.rtol,
                atol=self.rtol * 1e-2,
                events=(touchdown, fall),
                dense_output=True,
            )
            if sol.status < 0:
                fell = f"solver failure: {sol.message}"
                break
            self.steps += int(sol.t.size)
            t_end = float(sol.t[-1])
            while i_sample < sample_times.size and sample_times[i_sample] <= t_end:
                rows.append(
                    self._to_sample(
                        sample_times[i_sample], sol.sol(sample_times[i_sample]), self.stance, self.roll_origin
                    )
                )
                i_sample += 1
            x_end = sol.y[:, -1].copy()
            if sol.status == 1 and sol.t_events[1].size:
                self.t, self.x = t_end, x_end
                fell = "fell: the stance leg passed 90 deg"
                break
            if sol.status == 1 and sol.t_events[0].size:
                self.t = t_end
                if x_end[1] - x_end[0] > alpha0:
                    pre = self._to_sample(t_end, x_end, self.stance, self.roll_origin)
                    strikes.append(HeelStrike(t_end, 1 - self.stance, pre))
                    old_contact = self.roll_origin - self.params.foot_radius * x_end[0]
                    new_contact = old_contact + float(
                        gait.foot_contact_offset(
                            x_end[1], self.params.leg_length, self.params.foot_radius, self.params.foot_offset
                        )
                        - gait.foot_contact_offset(
                            x_end[0], self.params.leg_length, self.params.foot_radius, self.params.foot_offset
                        )
                    )
                    self.x = self._map(x_end, p)
                    self.stance = 1 - self.stance
                    self.roll_origin = new_contact + self.params.foot_radius * self.x[0]
                    if not np.all(np.isfinite(self.x)):
                        fell = "solver failure: non-finite post-impact state"
                else:
                    # scuffing at mid-stance (2.3.2's alpha_0 rule): step past the crossing
                    self.x = x_end
                    nudge = min(1e-9, t_target - self.t)
                    self.x = self.x + nudge * im.rhs(self.x, p)
                    self.t += nudge
            else:
                self.t, self.x = t_end, x_end
            if guard > 100000:
                fell = "solver failure: too many events"
        samples = np.array(rows) if rows else np.zeros((0, SAMPLE_WIDTH))
        return samples, strikes, fell


def _hunt_crossley_stepper(params: WalkerParams, state: np.ndarray, o: StepperOptions) -> Stepper:
    if o.integrator == "reference":
        from .reference import ReferenceStepper

        if o.smooth:
            raise ParameterError("smooth", "the reference path implements the exact sign(v) model only")
        return ReferenceStepper(params, state, 1e-8 if o.rtol is None else o.rtol, o.atol_scale)
    return _HuntCrossleyStepper(
        params, state, o.smooth, 1e-6 if o.rtol is None else o.rtol, o.atol_scale, o.max_step, o.initial_support
    )


def _impact_stepper(params: WalkerParams, state: np.ndarray, o: StepperOptions) -> Stepper:
    return _ImpactStepper(params, state, o.impact_variant, 1e-10 if o.rtol is None else o.rtol)


#: the integrator of each model of :data:`walker_sim.names.MODEL_SPECS`
STEPPERS: dict[str, Callable[[WalkerParams, np.ndarray, StepperOptions], Stepper]] = {
    "hunt_crossley": _hunt_crossley_stepper,
    "impact": _impact_stepper,
}


# ---------------------------------------------------------------------------------------------
class Simulator:
    """A walking trial that advances on request: ``advance(t)`` integrates to t, samples the
    kinematics at the requested times and returns the steps completed on the way.

    model: "hunt_crossley" (10 states, Q of 2.26) or "impact" (4 states of 2.4).
    integrator: "fast" (compiled Rodas4) or "reference" (scipy BDF on a plain numpy RHS; proposed model only).
    initial_support: (stance leg 0/1, double support) for the proposed model; default: the leading leg is the
    stance leg in single support (2.3.2), right for an initial state just after lift-off like (5.1).
    """

    def __init__(
        self,
        params: WalkerParams,
        model: str = "hunt_crossley",
        initial_state: Sequence[float] | np.ndarray | None = None,
        *,
        impact_variant: str = "thesis",
        smooth: bool = False,
        rtol: float | None = None,
        atol_scale: float = 1.0,
        max_step: float = 0.01,
        heel_strike_timeout: float = 3.0,
        integrator: str = "fast",
        initial_support: tuple[int, bool] | None = None,
    ):
        if model not in MODELS:
            raise ParameterError("model", f"must be one of {', '.join(MODELS)}, got {model!r}")
        self.params = params
        self.model = model
        if initial_state is None:
            initial_state = params.initial_state(model)
            if initial_state is None:
                raise ParameterError(
                    "initial_state",
                    f"parameter set {params.name!r} has no default initial state for the {model} model; give one",
                )
        self.initial_state = check_model_state(initial_state, model)
        if integrator not in ("fast", "reference"):
            raise ParameterError("integrator", f"must be 'fast' or 'reference', got {integrator!r}")
        options = StepperOptions(impact_variant, smooth, rtol, atol_scale, max_step, integrator, initial_support)
        self._stepper: Stepper = STEPPERS[model](params, self.initial_state, options)
        self.impact_variant = impact_variant if model == "impact" else None
        self.heel_strike_timeout = float(heel_strike_timeout)
        self.steps: list[gait.StepRecord] = []
        self.heel_strikes: list[HeelStrike] = []
        self.fell: str | None = None
        self._last_strike_time = 0.0
        self._previous_strike: HeelStrike | None = None

    @property
    def time(self) -> float:
        return self._stepper.time

    @property
    def integrator_steps(self) -> int:
        return self._stepper.integrator_steps

    def current_sample(self) -> np.ndarray:
        """The state now, as a SAMPLE_COLUMNS row."""
        return self._stepper.sample_now()

    def handoff(self) -> tuple[np.ndarray, tuple[int, bool] | None]:
        """A state on the current gait to start another simulation from, with its support mode.

        Proposed model: the state at the last heel strike (x reset to 0), with the old stance leg still in
        stance and double support on — exactly the integrator's state at that instant. Impact model: the
        current state (its first state is always the stance leg).
        """
        if self.model == "impact":
            return cast(_ImpactStepper, self._stepper).x.copy(), None
        if not self.heel_strikes:
            raise ValueError("no heel strike yet: simulate at least one step before a hand-off")
        strike = self.heel_strikes[-1]
        state = strike.sample[1:11].copy()
        state[0] = 0.0
        return state, (1 - strike.leg, True)

    def contact_forces(self, sample: np.ndarray) -> tuple[float, float, float, float]:
        """(N1, N2, Ff1, Ff2) in N for a sample row (NaN for the impact model)."""
        return self._stepper.forces(sample)

    def _step_from_strikes(self, previous: HeelStrike, strike: HeelStrike) -> gait.StepRecord:
        p = self.params
        s = strike.sample
        lead = float(s[3 + strike.leg])
        trail = float(s[3 + (1 - strike.leg)])
        period = strike.time - previous.time
        length = float(gait.step_length(lead, trail, p.leg_length, p.foot_radius, p.foot_offset))
        hip_velocity = (s[1] - previous.sample[1]) / period
        forces = self._stepper.forces(s)
        return gait.StepRecord(
            index=len(self.steps) + 1,
            heel_strike_time=strike.time,
            stance_leg=strike.leg + 1,
            step_period=period,
            step_length=length,
            hip_velocity=float(hip_velocity),
            lead_angle=lead,
            trail_angle=trail,
            normal_force=(forces[0], forces[1]),
            state=tuple(float(v) for v in s[1:11]),
        )

    def _strike_overdue(self) -> bool:
        return self.time >= self._last_strike_time + self.heel_strike_timeout - 1e-12

    def _no_strike_message(self) -> str:
        return f"stopped: no heel strike within {self.heel_strike_timeout:g} s"

    def next_section_crossing(self, section: int, t_target: float) -> np.ndarray | None:
        """Integrate to the next crossing of the Poincare section of POI event ``section`` (1..4, the events of
        :mod:`walker_analysis.stability.basin.poi`) and return its SAMPLE_COLUMNS row, or None when ``t_target`` (s)
        comes first or the walker falls (``fell`` is then set; the heel-strike timeout applies as in
        :meth:`advance`). The stability oracle's fast path: no samples, no step records (``steps`` is not
        extended). Proposed model on the fast integrator only."""
        if not isinstance(self._stepper, _HuntCrossleyStepper):
            raise ParameterError("model", "section crossings need the hunt_crossley model on the fast integrator")
        row = None
        while self.fell is None and row is None and self.time < t_target:
            deadline = self._last_strike_time + self.heel_strike_timeout
            row, self._last_strike_time, fell = self._stepper.advance_to_section(
                min(t_target, deadline), section, self._last_strike_time
            )
            if fell is None and row is None and self._strike_overdue():
                fell = self._no_strike_message()
            self.fell = fell
        return row

    def advance(self, t_target: float, sample_times: Sequence[float] | np.ndarray | None = None) -> Advance:
        """Integrate to ``t_target`` (s). After a fall, nothing more happens (fell stays set)."""
        times = np.zeros(0) if sample_times is None else np.asarray(sample_times, dtype=np.float64)
        if self.fell is not None or t_target <= self.time:
            return Advance(np.zeros((0, SAMPLE_WIDTH)), [], [], self.fell)
        deadline = self._last_strike_time + self.heel_strike_timeout
        end = min(t_target, deadline)
        samples, strikes, fell = self._stepper.advance(end, times[times <= end])
        new_steps: list[gait.StepRecord] = []
        for strike in strikes:
            if self._previous_strike is not None:
                record = self._step_from_strikes(self._previous_strike, strike)
                self.steps.append(record)
                new_steps.append(record)
            self._previous_strike = strike
            self._last_strike_time = strike.time
            self.heel_strikes.append(strike)
        if fell is None and self._strike_overdue():
            fell = self._no_strike_message()
        if fell is None and end < t_target:
            more = self.advance(t_target, times[times > end])
            return Advance(
                np.vstack([samples, more.samples]), new_steps + more.steps, strikes + more.heel_strikes, more.fell
            )
        self.fell = fell
        return Advance(samples, new_steps, strikes, fell)


def simulate(
    params: WalkerParams,
    model: str = "hunt_crossley",
    duration: float = 30.0,
    initial_state: Sequence[float] | np.ndarray | None = None,
    *,
    sample_rate: float | None = None,
    impact_variant: str = "thesis",
    smooth: bool = False,
    rtol: float | None = None,
    max_steps: int | None = None,
    wall_time_limit: float | None = None,
    progress: Callable[[float], None] | None = None,
    stop: Callable[[], bool] | None = None,
    **kwargs: Any,
) -> SimulationResult:
    """Simulate a walking trial of ``duration`` s; optionally sample the kinematics at ``sample_rate`` Hz.

    Stops early when the walker falls, after ``max_steps`` steps, past ``wall_time_limit`` s of wall time,
    or when ``stop()`` is true after a 1 s chunk (e.g. Ctrl-C, :class:`walker_sim.longrun.Interrupt`); then
    ``fell`` says why and the result holds the steps so far.
    """
    if not (duration > 0 and math.isfinite(duration)):
        raise ParameterError("duration", f"must be a positive number of seconds, got {duration}")
    sim = Simulator(params, model, initial_state, impact_variant=impact_variant, smooth=smooth, rtol=rtol, **kwargs)
    start = time.perf_counter()
    chunks: list[np.ndarray] = []
    chunk = 1.0
    t = 0.0
    reason = None
    while t < duration:
        t_next = min(duration, t + chunk)
        times = None
        if sample_rate:
            k0 = int(math.ceil(t * sample_rate - 1e-9)) if t > 0 else 0
            k1 = int(math.floor(t_next * sample_rate + 1e-9))
            times = np.arange(k0, k1 + 1) / sample_rate
            if t > 0:
                times = times[times > t]
        adv = sim.advance(t_next, times)
        if sample_rate:
            chunks.append(adv.samples)
        t = t_next
        if progress is not None:
            progress(t)
        if adv.fell is not None:
            reason = adv.fell
            break
        if max_steps is not None and len(sim.steps) >= max_steps:
            break
        if wall_time_limit is not None and time.perf_counter() - start > wall_time_limit:
            reason = f"wall-time limit of {wall_time_limit:g} s reached at t = {sim.time:.3f} s"
            break
        if stop is not None and t < duration and stop():
            reason = f"interrupted at t = {sim.time:.3f} s"
            break
    samples = np.vstack(chunks) if chunks else None
    return SimulationResult(
        model=model,
        params=params,
        initial_state=sim.initial_state,
        duration=sim.time,
        steps=sim.steps,
        fell=reason,
        samples=samples,
        heel_strikes=sim.heel_strikes,
        impact_variant=sim.impact_variant,
        integrator_steps=sim.integrator_steps,
        wall_time=time.perf_counter() - start,
    )
