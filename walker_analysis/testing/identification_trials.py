"""Synthetic trials with known, perturbed model parameters for the identification's tests and studies (test
data; no production module imports it).

The walker is simulated with the true parameters and recorded through the emulated Q8 and the DAQ engine
(:func:`walker_analysis.testing.rig_synthetic.write_rig_trial`: 7200-count encoders, the accelerometer's volts
with the rig config's noise through the 14-bit ADC), placed with the feet locked (the encoders' zero), standing,
then walking where the simulator starts it (the parameter set's own initial state (5.1), else a heel strike
on its gait) or, with ``start_from``, from its gait reached by continuation from that walker's.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import yaml

from walker_sim.gait_start import walk_onto_gait
from walker_sim.params import WalkerParams, load_params

from .rig_synthetic import RigTrialTruth, write_rig_trial

#: The perturbations of the recovery study: (name, {field: factor}, ramp angle change in rad).
PERTURBATIONS: dict[str, tuple[dict[str, float], float]] = {
    "kd_x0.5": (
        {"contact_damping": 0.5, "contact_stiffness": 1.5, "static_friction": 0.8, "coulomb_friction": 0.8},
        math.radians(0.3),
    ),
    "kd_x2": (
        {"contact_damping": 2.0, "contact_stiffness": 1.5, "static_friction": 0.8, "coulomb_friction": 0.8},
        math.radians(0.3),
    ),
}


def perturbed(
    base: str | WalkerParams, factors: dict[str, float], ramp_change: float = 0.0, name: str = "truth"
) -> WalkerParams:
    """``base`` with each field of ``factors`` multiplied and the ramp angle changed by ``ramp_change`` rad."""
    p = base if isinstance(base, WalkerParams) else load_params(base)
    changes: dict[str, Any] = {f: float(getattr(p, f)) * k for f, k in factors.items()}
    changes["ramp_angle"] = p.ramp_angle + ramp_change
    return p.replace(name=name, label=name, **changes)


def write_params_yaml(params: WalkerParams, path: Path) -> Path:
    """A walker_sim parameter file (SI, rad) of ``params``."""
    data = {k: v for k, v in params.to_dict().items() if k not in ("provenance", "name")}
    path.write_text(yaml.safe_dump(data))
    return path


def write_trial(
    path: Path | str, params: WalkerParams, walk: float = 20.0, seed: int = 0, start_from: WalkerParams | None = None
) -> RigTrialTruth:
    """Record ``walk`` s of walking of ``params`` through the emulated rig into the bag ``path``; the true
    parameters are also written next to it as ``<path>.truth.yaml``. ``start_from``: a walker whose own initial
    state walks; ``params`` then walks from a heel strike on its gait, reached by continuation (5.2) from it
    (the thesis's way from L#4 to the other trials), instead of from its parameter set's initial state."""
    path = Path(path)
    yaml_path = write_params_yaml(params, path.with_name(path.name + ".truth.yaml"))
    state, support = None, None
    if start_from is not None:
        gait = walk_onto_gait(params, start_from)
        state, support = tuple(float(v) for v in gait.state), gait.support
    return write_rig_trial(
        path,
        scenario=f"locked:1,stand:2,walk:{walk:g}",
        params=str(yaml_path),
        seed=seed,
        label=params.label or None,
        initial_state=state,
        initial_support=support,
    )
