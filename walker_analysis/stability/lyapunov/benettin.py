"""Lyapunov spectrum of the smooth proposed model by Benettin's method (thesis 4.2, 4.2.1 algorithm 4.9).

The fiducial trajectory and the linearised n-ellipsoid V (4.2)-(4.3), started at V = I, are integrated
together (:mod:`.variational`); the basis is re-orthonormalised by Gram-Schmidt (4.4)-(4.8) and
lambda_i(t) = (1/t) sum ln ||z_i|| (4.9). The smooth sign of (4.11)-(4.12) makes the Jacobian exist.

Re-orthonormalisation interval: by default adaptive, each integrator step split into pieces that
spread the basis by at most :data:`.variational.PIECE_SPREAD` e-folds (needed: the bristle modes
contract by e^-700 per integrator step). ``reorth_interval`` > 0 instead re-orthonormalises every
that many seconds, like the thesis's fixed t_step; then the most negative exponents are capped near
ln(eps)/t_step (a column's component along a direction contracted below eps relative to the others is
lost in rounding).

Liouville (default, adaptive pieces): only the first nine columns are propagated; the tenth exponent is the
time average of tr J minus the other nine (the sum of all exponents is the mean divergence, exactly for each
Magnus factor), and its column is kept as the orthogonal complement. The stance bristle's -2.9e5 1/s sets most
of a step's spread, so this needs about 1/5 of the pieces; ``liouville_last=False`` resolves all ten by
Gram-Schmidt (the baseline of ``bench/bench_lyapunov.py``; both agree to the tail's noise, tested).

A long run is checkpointed (``.npz``: state, basis, sums, running exponents) and resumed from it.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from walker_sim import hc_integrator as integ
from walker_sim import hunt_crossley as hc
from walker_sim.params import WalkerParams

from .. import variational as var

N = hc.N_STATES
CHECKPOINT_FORMAT = "walker_lyapunov/1"


@dataclass(frozen=True)
class LyapunovSettings:
    smooth: bool = True  # (4.11)-(4.12); the exact sign has no Jacobian at v = 0
    rtol: float = 1e-8  # 1e-9 moves the exponents by < 0.1 % at 1.5x the cost
    atol_scale: float = 1e-2
    max_step: float = 0.01  # s
    reorth_interval: float = 0.0  # s; 0 = adaptive pieces (see module doc)
    liouville_last: bool = True  # adaptive pieces: lambda_10 = <tr J> - (lambda_1 + ... + lambda_9)
    record_interval: float = 1.0  # simulated s between saved running exponents
    checkpoint_every: float = 60.0  # wall s between checkpoint writes
    wall_time_limit: float = math.inf


@dataclass
class LyapunovRun:
    params_name: str
    settings: LyapunovSettings
    duration: float  # simulated s covered
    times: np.ndarray  # (n,) s
    running: np.ndarray  # (n, 10) lambda_i(t), 1/s (4.9), descending order of the basis
    exponents: np.ndarray  # (10,) at the end
    tail_mean: np.ndarray  # (10,) mean of the running exponents over the last 1/8.45 of the run
    tail_std: np.ndarray  # (10,)
    trace_mean: float  # time average of tr J, 1/s (equals the sum for an exact spectrum)
    reorthonormalisations: int
    wall_time: float  # s, this session
    wall_time_total: float  # s, all sessions incl. resumed ones
    status: str  # "done" | "fell" | "solver" | "wall_time"
    message: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "params": self.params_name,
            "settings": asdict(self.settings),
            "duration_s": self.duration,
            "exponents_per_s": self.exponents.tolist(),
            "tail_mean_per_s": self.tail_mean.tolist(),
            "tail_std_per_s": self.tail_std.tolist(),
            "exponent_sum_per_s": float(self.exponents.sum()),
            "trace_mean_per_s": self.trace_mean,
            "reorthonormalisations": self.reorthonormalisations,
            "wall_time_s": self.wall_time,
            "wall_time_total_s": self.wall_time_total,
            "status": self.status,
            "message": self.message,
        }


@dataclass
class _State:
    y: np.ndarray
    f: np.ndarray
    ctrl: np.ndarray
    acc: np.ndarray
    basis: np.ndarray
    logsum: np.ndarray
    t0: float
    times: list[float] = field(default_factory=list)
    running: list[np.ndarray] = field(default_factory=list)
    wall_before: float = 0.0


def _fresh(params: WalkerParams, state: np.ndarray, support: tuple[int, bool] | None, smooth: bool) -> _State:
    y = np.array(state, dtype=float)
    sup = (int(hc.initial_stance(y)), False) if support is None else (int(support[0]), bool(support[1]))
    ctrl = np.zeros(integ.CTRL_SIZE)
    ctrl[integ.CTRL_H] = 1e-5
    ctrl[integ.CTRL_STANCE] = sup[0]
    ctrl[integ.CTRL_DOUBLE] = 1.0 if sup[1] else 0.0
    return _State(
        y,
        hc.rhs(y, params.as_array(), sup[0], sup[1], smooth),
        ctrl,
        np.zeros(var.ACC_SIZE),
        np.eye(N),
        np.zeros(N),
        0.0,
    )


def save_checkpoint(path: Path, params: WalkerParams, settings: LyapunovSettings, st: _State, wall: float) -> None:
    """Write atomically (a crash mid-write leaves the previous checkpoint)."""
    tmp = path.with_suffix(".tmp.npz")
    np.savez(
        tmp,
        format=CHECKPOINT_FORMAT,
        params=json.dumps(params.to_dict(), default=str),
        settings=json.dumps(asdict(settings)),
        y=st.y,
        f=st.f,
        ctrl=st.ctrl,
        acc=st.acc,
        basis=st.basis,
        logsum=st.logsum,
        t0=st.t0,
        times=np.array(st.times),
        running=np.array(st.running).reshape(-1, N),
        wall=wall,
    )
    tmp.replace(path)


def load_checkpoint(path: Path, params: WalkerParams, settings: LyapunovSettings) -> _State:
    """Read a checkpoint; refuses one of another format, parameter set or integration settings."""
    with np.load(path, allow_pickle=False) as d:
        fmt = str(d["format"]) if "format" in d else "unknown"
        if fmt != CHECKPOINT_FORMAT:
            raise ValueError(
                f"{path}: checkpoint format {fmt!r}, this version reads {CHECKPOINT_FORMAT!r}: "
                f"start a new run (without --resume)"
            )
        saved = json.loads(str(d["settings"]))
        for key in ("smooth", "rtol", "atol_scale", "max_step", "reorth_interval"):
            if saved.get(key) != getattr(settings, key):
                raise ValueError(f"{path}: checkpoint has {key} = {saved.get(key)}, this run {getattr(settings, key)}")
        saved_p = np.array(
            [
                json.loads(str(d["params"]))[k]
                for k in ("leg_length", "com_distance", "ramp_angle", "hip_mass", "radius_of_gyration")
            ]
        )
        mine = np.array(
            [params.leg_length, params.com_distance, params.ramp_angle, params.hip_mass, params.radius_of_gyration]
        )
        if not np.allclose(saved_p, mine, rtol=1e-12, atol=0):
            raise ValueError(f"{path}: checkpoint belongs to another parameter set")
        return _State(
            d["y"].copy(),
            d["f"].copy(),
            d["ctrl"].copy(),
            d["acc"].copy(),
            d["basis"].copy(),
            d["logsum"].copy(),
            float(d["t0"]),
            list(d["times"]),
            list(d["running"]),
            float(d["wall"]),
        )


def lyapunov_spectrum(
    params: WalkerParams,
    state: np.ndarray,
    duration: float,
    support: tuple[int, bool] | None = None,
    settings: LyapunovSettings = LyapunovSettings(),
    *,
    checkpoint: str | Path | None = None,
    resume: bool = False,
    progress: Callable[[float, np.ndarray], None] | None = None,
    stop: Callable[[], bool] | None = None,
) -> LyapunovRun:
    """Benettin's Lyapunov spectrum from ``state`` (best on the gait) over ``duration`` simulated s.

    ``stop()`` true after a record interval (Ctrl-C): the checkpoint is written and the run returns with status
    ``interrupted``; resuming from the checkpoint gives the same numbers as a run that was never stopped."""
    if not (duration > 0 and math.isfinite(duration)):
        raise ValueError(f"duration must be a positive number of seconds, got {duration}")
    path = Path(checkpoint) if checkpoint else None
    st = (
        load_checkpoint(path, params, settings)
        if resume and path is not None and path.exists()
        else _fresh(params, state, support, settings.smooth)
    )
    p = params.as_array()
    atol = integ.default_atol(settings.atol_scale)
    dummy = np.zeros((1, N, N))
    columns = var.LIOUVILLE_COLUMNS if settings.liouville_last and settings.reorth_interval <= 0 else N
    start = time.perf_counter()
    last_save = start
    status, message = "done", f"integrated {duration:g} s"
    while st.ctrl[integ.CTRL_T] < duration - 1e-12:
        t_next = min(duration, float(st.ctrl[integ.CTRL_T]) + settings.record_interval)
        code, _ = var.advance_variational(
            st.y,
            st.f,
            st.ctrl,
            st.acc,
            p,
            settings.smooth,
            t_next,
            settings.rtol,
            atol,
            settings.max_step,
            False,
            var.MODE_BENETTIN,
            st.basis,
            dummy,
            st.logsum,
            settings.reorth_interval,
            -1,
            0,
            -1,
            columns,
        )
        t = float(st.ctrl[integ.CTRL_T])
        if code != integ.STATUS_OK:
            status = "fell" if code == integ.STATUS_FELL else "solver"
            message = (
                f"fell at t = {t:.3f} s"
                if code == integ.STATUS_FELL
                else f"solver failure at t = {t:.6f} s (status {code})"
            )
            break
        st.times.append(t)
        st.running.append(st.logsum / (t - st.t0))
        now = time.perf_counter()
        if progress is not None:
            progress(t, st.running[-1])
        if path is not None and now - last_save > settings.checkpoint_every:
            save_checkpoint(path, params, settings, st, st.wall_before + now - start)
            last_save = now
        if now - start > settings.wall_time_limit:
            status, message = "wall_time", f"wall-time limit {settings.wall_time_limit:g} s reached at t = {t:.1f} s"
            break
        if stop is not None and stop():
            status, message = "interrupted", f"interrupted at t = {t:.1f} s of {duration:g} s"
            break
    wall = time.perf_counter() - start
    if path is not None:
        save_checkpoint(path, params, settings, st, st.wall_before + wall)
    times = np.array(st.times)
    running = np.array(st.running).reshape(-1, N)
    t_end = float(st.ctrl[integ.CTRL_T])
    if running.shape[0] == 0:
        return LyapunovRun(
            params.name,
            settings,
            t_end,
            times,
            running,
            np.full(N, np.nan),
            np.full(N, np.nan),
            np.full(N, np.nan),
            math.nan,
            0,
            wall,
            st.wall_before + wall,
            status,
            message,
        )
    tail = times >= times[-1] * (1.0 - 1000.0 / 8450.0)  # the thesis averaged T = 7450..8450 s
    return LyapunovRun(
        params.name,
        settings,
        t_end,
        times,
        running,
        running[-1].copy(),
        running[tail].mean(axis=0),
        running[tail].std(axis=0),
        float(st.acc[var.ACC_TRACE]) / max(t_end - st.t0, 1e-300),
        int(st.acc[var.ACC_PIECES]),
        wall,
        st.wall_before + wall,
        status,
        message,
    )


#: Thesis table 5.4 as read (see docs/stability.md): exponents 8 and 9 printed "-23670207", "-29346903"
THESIS_TABLE_5_4 = np.array(
    [0.0, -0.01341, -2.25988, -2.25958, -3.88372, -69.30363, -80.29741, -236.70207, -293.46903, -7413.16]
)
