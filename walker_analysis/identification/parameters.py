"""The model parameters an identification may free, and how the fit sees them (scaled, bounded).

Positive parameters are fitted as u = ln(value / start) (a relative change, the same for a stiffness of 1e6 and a
friction coefficient of 0.3); the ramp angle, which may be any sign, as u = (value - start) / 1 deg. Each has
bounds in u that keep the model physical (e.g. a factor of 10 either way of the starting value).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from walker_sim.params import ARRAY_FIELDS, P, WalkerParams, parameter_ranges

from .errors import IdentificationError

#: Short names (the thesis's symbols) accepted for the parameters, e.g. ``--free kd,ks,mu_s,mu_k,gamma``.
ALIASES: dict[str, str] = {
    "kd": "contact_damping",
    "ks": "contact_stiffness",
    "mu_s": "static_friction",
    "mu_k": "coulomb_friction",
    "mu_c": "coulomb_friction",
    "gamma": "ramp_angle",
    "sigma0": "bristle_stiffness",
    "sigma1": "bristle_damping",
    "vs": "stribeck_velocity",
    "b": "com_distance",
    "rg": "radius_of_gyration",
    "m": "leg_mass",
    "M": "hip_mass",
    "rho": "foot_radius",
    "l": "leg_length",
    "delta": "foot_offset",
}
SYMBOLS: dict[str, str] = {}
for _short, _field in ALIASES.items():
    SYMBOLS.setdefault(_field, _short)

#: The default free set of the study: the contact and friction parameters and the ramp angle.
DEFAULT_FREE: tuple[str, ...] = (
    "contact_damping",
    "contact_stiffness",
    "static_friction",
    "coulomb_friction",
    "ramp_angle",
)
#: Fitted on a linear scale (u = change / scale) rather than a log one: angles, which may be zero or negative.
LINEAR_SCALE: dict[str, float] = {"ramp_angle": math.radians(1.0), "foot_offset": math.radians(1.0)}
LOG_BOUND = math.log(10.0)  # positive parameters: within a factor of 10 of the start
LINEAR_BOUND = 3.0  # angles: within 3 scale units (3 deg) of the start
#: SI unit of each freeable field, for the reports.
UNITS: dict[str, str] = {
    "contact_damping": "N s/m^2.5",
    "contact_stiffness": "N/m^1.5",
    "static_friction": "-",
    "coulomb_friction": "-",
    "ramp_angle": "rad",
    "bristle_stiffness": "1/m",
    "bristle_damping": "s/m",
    "stribeck_velocity": "m/s",
    "com_distance": "m",
    "radius_of_gyration": "m",
    "leg_mass": "kg",
    "hip_mass": "kg",
    "foot_radius": "m",
    "leg_length": "m",
    "foot_offset": "rad",
}


class FreeParameterError(IdentificationError, ValueError):
    """An unknown or unfreeable parameter name."""


def resolve_names(names: Sequence[str]) -> tuple[str, ...]:
    """Field names of ``names`` (aliases or walker_sim field names), in order, without repeats."""
    out: list[str] = []
    for raw in names:
        name = ALIASES.get(raw.strip(), raw.strip())
        if name not in UNITS or name not in ARRAY_FIELDS:
            known = ", ".join(sorted(set(ALIASES) | set(UNITS)))
            raise FreeParameterError(f"cannot free {raw!r}: not a model parameter (known: {known})")
        if name not in out:
            out.append(name)
    if not out:
        raise FreeParameterError("no parameter to free")
    return tuple(out)


@dataclass(frozen=True)
class ParameterMap:
    """The free parameters of a fit: u (the fitted, scaled values) <-> the model's packed parameter array."""

    start: WalkerParams
    names: tuple[str, ...]

    @property
    def size(self) -> int:
        return len(self.names)

    def is_log(self, name: str) -> bool:
        return name not in LINEAR_SCALE

    def values(self, u: np.ndarray) -> np.ndarray:
        """SI values of the free parameters at u."""
        out = np.empty(self.size)
        for i, name in enumerate(self.names):
            v0 = float(getattr(self.start, name))
            out[i] = v0 * math.exp(u[i]) if self.is_log(name) else v0 + u[i] * LINEAR_SCALE[name]
        return out

    def to_u(self, values: Sequence[float]) -> np.ndarray:
        out = np.empty(self.size)
        for i, (name, v) in enumerate(zip(self.names, values)):
            v0 = float(getattr(self.start, name))
            out[i] = math.log(v / v0) if self.is_log(name) else (v - v0) / LINEAR_SCALE[name]
        return out

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) of u: a factor of 10 (log) or 3 deg (angles), inside walker_sim's allowed ranges."""
        low, high = np.empty(self.size), np.empty(self.size)
        ranges = parameter_ranges()
        for i, name in enumerate(self.names):
            v0 = float(getattr(self.start, name))
            r_lo, r_hi, _ = ranges[name]
            if self.is_log(name):
                lo, hi = -LOG_BOUND, LOG_BOUND
                if math.isfinite(r_hi):
                    hi = min(hi, math.log(r_hi / v0))
                if r_lo > 0:
                    lo = max(lo, math.log(r_lo / v0))
            else:
                s = LINEAR_SCALE[name]
                lo, hi = max(-LINEAR_BOUND, (r_lo - v0) / s), min(LINEAR_BOUND, (r_hi - v0) / s)
            low[i], high[i] = lo, hi
        return low, high

    def packed(self, u: np.ndarray, base: np.ndarray | None = None) -> np.ndarray:
        """walker_sim's packed parameter array (WalkerParams.as_array layout) with the free values at u."""
        p = (self.start.as_array() if base is None else base).copy()
        for name, v in zip(self.names, self.values(u)):
            p[P[name]] = v
            if name == "ramp_angle":
                p[P["cos_ramp_angle"]], p[P["sin_ramp_angle"]] = math.cos(v), math.sin(v)
            elif name == "foot_offset":
                p[P["cos_foot_offset"]], p[P["sin_foot_offset"]] = math.cos(v), math.sin(v)
        return p

    def params(self, u: np.ndarray, name: str = "identified") -> WalkerParams:
        """Validated WalkerParams with the free values at u (ParameterError if they are unphysical)."""
        changes = {n: float(v) for n, v in zip(self.names, self.values(u))}
        return self.start.replace(name=name, **changes)
