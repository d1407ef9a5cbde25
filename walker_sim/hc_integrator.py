"""Compiled simulator loop of the Hunt-Crossley/LuGre walker: heel-strike events and output sampling.

The steps, error control, support state machine (2.3.2, checked after every accepted step, as the thesis
does) and heel-strike location are the Rodas4 driver of :mod:`walker_sim.rodas4`, shared with the
variational integrator of the stability studies. This loop adds what the simulator needs: heel-strike
event rows and samples at given times (dense output of the driver). The whole loop runs compiled with
no Python per step.
"""

from __future__ import annotations

from numba import njit

from . import hunt_crossley as hc
from . import rodas4 as r4

# the driver's status codes, control-vector layout and tolerances are this module's interface too
from .rodas4 import (
    CTRL_DOUBLE,
    CTRL_H,
    CTRL_NREJECT,
    CTRL_NSTEPS,
    CTRL_SIZE,
    CTRL_STANCE,
    CTRL_T,
    STATUS_FELL,
    STATUS_NOT_FINITE,
    STATUS_OK,
    STATUS_STEP_UNDERFLOW,
    default_atol,
)

__all__ = [
    "advance",
    "advance_to_section",
    "SECTION_ROW_SIZE",
    "default_atol",
    "EV_TIME",
    "EV_LEG",
    "EV_STATE",
    "EV_SIZE",
    "CTRL_T",
    "CTRL_H",
    "CTRL_STANCE",
    "CTRL_DOUBLE",
    "CTRL_NSTEPS",
    "CTRL_NREJECT",
    "CTRL_SIZE",
    "STATUS_OK",
    "STATUS_FELL",
    "STATUS_STEP_UNDERFLOW",
    "STATUS_NOT_FINITE",
]

N = hc.N_STATES

# Layout of a heel-strike event row
EV_TIME = 0
EV_LEG = 1  # the leg that struck (0 or 1): it becomes the stance leg
EV_STATE = 2  # 10 states at the strike follow
EV_SIZE = 2 + N


@njit(cache=True)
def advance(y, f, ctrl, p, smooth, t_target, rtol, atol, hmax, sample_times, samples, events, max_events):
    """Integrate from ctrl[CTRL_T] to t_target in place.

    y (10,) state, f (10,) its derivative under the current support mode (kept consistent);
    sample_times: sorted times in (t, t_target] written to ``samples`` rows as [t, Q(10), stance, double];
    events: heel strikes found, rows of EV_SIZE. Stops early when ``max_events`` strikes are found.
    Returns (status, number of samples written, number of events written).
    """
    J, jwork, W, Winv, work6, K, ystage, fstage, rhs_v, ynew, fnew, tmp = r4.new_workspace()
    t, h, stance, double = r4.load_control(ctrl)
    n_samples = sample_times.shape[0]
    i_sample = 0
    n_events = 0
    status = STATUS_OK
    # samples at or before the current time (e.g. t itself at the very start)
    while i_sample < n_samples and sample_times[i_sample] <= t:
        samples[i_sample, 0] = sample_times[i_sample]
        for i in range(N):
            samples[i_sample, 1 + i] = y[i]
        samples[i_sample, 1 + N] = stance
        samples[i_sample, 2 + N] = 1.0 if double else 0.0
        i_sample += 1
    while t < t_target:
        outcome, h, err, last = r4.try_step(
            y,
            f,
            t,
            h,
            t_target,
            True,
            hmax,
            p,
            stance,
            double,
            smooth,
            rtol,
            atol,
            J,
            jwork,
            W,
            Winv,
            work6,
            K,
            ystage,
            fstage,
            rhs_v,
            ynew,
            fnew,
        )
        if outcome == r4.STEP_REJECTED:
            continue
        if outcome != r4.STEP_ACCEPTED:
            status = outcome
            break
        t_new = t + h if not last else t_target
        # heel strike: the swing foot reaches the ramp during this step
        frac = r4.touchdown_fraction(y, f, ynew, fnew, h, p, stance, double, -1, tmp)
        if frac >= 0.0 and n_events < events.shape[0]:
            r4.hermite(y, f, ynew, fnew, h, frac, tmp)
            events[n_events, EV_TIME] = t + frac * h
            events[n_events, EV_LEG] = 1 - stance
            for i in range(N):
                events[n_events, EV_STATE + i] = tmp[i]
            n_events += 1
        # samples inside (t, t_new]
        while i_sample < n_samples and sample_times[i_sample] <= t_new:
            r4.hermite(y, f, ynew, fnew, h, (sample_times[i_sample] - t) / h, tmp)
            samples[i_sample, 0] = sample_times[i_sample]
            for i in range(N):
                samples[i_sample, 1 + i] = tmp[i]
            samples[i_sample, 1 + N] = stance
            samples[i_sample, 2 + N] = 1.0 if double else 0.0
            i_sample += 1
        t = t_new
        r4.commit_step(y, f, ynew, fnew, ctrl)
        stance, double, h, fell = r4.next_step(y, f, p, stance, double, smooth, h, err)
        if fell:
            status = STATUS_FELL
            break
        if n_events >= max_events:
            break
    r4.store_control(ctrl, t, h, stance, double)
    return status, i_sample, n_events


# Layout of a section-crossing row: the same columns as a sample (t, Q(10), stance, double)
SECTION_ROW_SIZE = 3 + N


@njit(cache=True)
def advance_to_section(y, f, ctrl, p, smooth, t_target, rtol, atol, hmax, section, row, last_strike):
    """Integrate from ctrl[CTRL_T] until the next crossing of the Poincare section of event ``section`` (1..4,
    :func:`walker_sim.rodas4.section_index`), a fall, or t_target, in place.

    The crossing is looked for on every accepted step under that step's support (the event's leg is a role,
    swing or stance, so a support switch is never a crossing) and located on the dense output by bisection;
    ``row`` (SECTION_ROW_SIZE) gets [t, Q(10), stance, double] there. The loop stops at the end of the step
    that holds it. This is the basin oracle's hot path: no samples, no Python per crossing search.
    ``last_strike`` (1,): time of the last heel strike, updated (the caller's heel-strike timeout).
    Returns (status, found).
    """
    J, jwork, W, Winv, work6, K, ystage, fstage, rhs_v, ynew, fnew, tmp = r4.new_workspace()
    t, h, stance, double = r4.load_control(ctrl)
    status = STATUS_OK
    found = False
    while t < t_target:
        outcome, h, err, last = r4.try_step(
            y,
            f,
            t,
            h,
            t_target,
            True,
            hmax,
            p,
            stance,
            double,
            smooth,
            rtol,
            atol,
            J,
            jwork,
            W,
            Winv,
            work6,
            K,
            ystage,
            fstage,
            rhs_v,
            ynew,
            fnew,
        )
        if outcome == r4.STEP_REJECTED:
            continue
        if outcome != r4.STEP_ACCEPTED:
            status = outcome
            break
        t_new = t + h if not last else t_target
        k, direction = r4.section_index(section, stance)
        if direction * y[k] < 0.0 and direction * ynew[k] >= 0.0:
            frac = (
                1.0
                if direction * ynew[k] == 0.0
                else r4.bisect_crossing(y, f, ynew, fnew, h, p, -1, k, -direction, tmp)
            )
            r4.hermite(y, f, ynew, fnew, h, frac, tmp)
            row[0] = t + frac * h
            for i in range(N):
                row[1 + i] = tmp[i]
            row[1 + N] = stance
            row[2 + N] = 1.0 if double else 0.0
            found = True
        strike = r4.touchdown_fraction(y, f, ynew, fnew, h, p, stance, double, -1, tmp)
        if strike >= 0.0:
            last_strike[0] = t + strike * h
        t = t_new
        r4.commit_step(y, f, ynew, fnew, ctrl)
        stance, double, h, fell = r4.next_step(y, f, p, stance, double, smooth, h, err)
        if fell:
            status = STATUS_FELL
            break
        if found:
            break
    r4.store_control(ctrl, t, h, stance, double)
    return status, found
