"""Walker parameter sets (thesis Tables 3.1-3.3, 5.1-5.3, 5.5-5.7), loaded from YAML.

All quantities are SI (m, kg, s, rad, N). The YAML files under ``walker_sim/params``
store angles in degrees (keys ending in ``_deg``) because the thesis prints them so;
:func:`load_params` converts them.  Each file carries a ``provenance`` block that says
how every OCR-damaged number of the thesis was read.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .errors import WalkerSimError
from .names import MODEL_SPECS, model_spec

GRAVITY = 9.81  # m/s^2, the thesis's value


class ParameterError(WalkerSimError, ValueError):
    """A parameter is missing, of the wrong type or outside its physical range."""

    def __init__(self, field_name: str, message: str):
        super().__init__(f"{field_name}: {message}")
        self.field_name = field_name


@dataclass(frozen=True)
class WalkerParams:
    """Parameters of the two-link arc-foot walker (thesis figure 2.1, Table 5.1).

    Geometry and inertia (thesis symbols in brackets):
      leg_length [l] m, foot_radius [rho] m, foot_offset [delta] rad,
      com_distance [b] m from the hip, radius_of_gyration [r_g] m about the leg CoM,
      leg_mass [m] kg (each leg pair), hip_mass [M] kg, ramp_angle [gamma] rad.
    Contact (Hunt-Crossley, eq. 2.19, n = p = 3/2, q = 1):
      contact_stiffness [k_s] N/m^1.5, contact_damping [k_d] N s/m^2.5.
    Friction (LuGre, eqs. 2.21-2.23, normalised by the normal force):
      static_friction [mu_s], coulomb_friction [mu_c], bristle_stiffness [sigma_0] 1/m,
      bristle_damping [sigma_1] s/m, stribeck_velocity [v_s] m/s.
    Swing-leg clearance (2.3.2): min_inner_leg_angle [alpha_0] rad.
    Smooth LuGre (4.2.2, eq. 4.12): sign_smoothing [k_v] s/m.
    """

    leg_length: float
    foot_radius: float
    foot_offset: float
    ramp_angle: float
    leg_mass: float
    hip_mass: float
    com_distance: float
    radius_of_gyration: float
    static_friction: float = 0.38
    coulomb_friction: float = 0.30
    contact_stiffness: float = 9.392e5
    contact_damping: float = 1.6879e7
    bristle_stiffness: float = 1.0e5
    bristle_damping: float = 2.0 * math.sqrt(1.0e5)
    stribeck_velocity: float = 1.0e-4
    min_inner_leg_angle: float = math.radians(10.0)
    sign_smoothing: float = 1.0e8
    gravity: float = GRAVITY
    name: str = "custom"
    label: str = ""
    initial_state_hunt_crossley: tuple[float, ...] | None = None
    initial_state_impact: tuple[float, ...] | None = None
    # the parameter set whose gait the initial states above belong to ("" = this one); a trial of a set whose
    # states are borrowed starts from its own gait instead (walker_sim.gait_start)
    initial_state_from: str = ""
    provenance: Mapping[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        validate(self)

    # Derived quantities -------------------------------------------------------------
    @property
    def total_mass(self) -> float:
        """2m + M, kg."""
        return 2.0 * self.leg_mass + self.hip_mass

    @property
    def foot_to_com(self) -> float:
        """c = l - b, the distance from the foot end of the leg to the leg CoM (2.46), m."""
        return self.leg_length - self.com_distance

    def static_deflection(self) -> float:
        """Foot-sole deflection of a standing walker on one foot, from (5.3), m."""
        load = self.total_mass * self.gravity * math.cos(self.ramp_angle)
        return (load / self.contact_stiffness) ** (2.0 / 3.0)

    def initial_state(self, model: str) -> tuple[float, ...] | None:
        """The parameter set's initial state for ``model`` (None: it has none)."""
        return getattr(self, model_spec(model).initial_state_field)

    def replace(self, **changes: Any) -> WalkerParams:
        return dataclasses.replace(self, **changes)

    def as_array(self) -> np.ndarray:
        """Pack for compiled code: the fields in the order of :data:`ARRAY_FIELDS`, then :data:`DERIVED_FIELDS`."""
        values = [float(getattr(self, f)) for f in ARRAY_FIELDS]
        ramp, offset = float(self.ramp_angle), float(self.foot_offset)
        return np.array(values + [math.cos(ramp), math.sin(ramp), math.cos(offset), math.sin(offset)], dtype=np.float64)

    def to_dict(self) -> dict[str, Any]:
        """SI values of every field (angles in rad), JSON/YAML friendly."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, tuple):
                value = list(value)
            elif isinstance(value, Mapping):
                value = dict(value)
            out[f.name] = value
        return out


# Order of the packed parameter vector used by the compiled models.
ARRAY_FIELDS: tuple[str, ...] = (
    "leg_length",
    "foot_radius",
    "foot_offset",
    "ramp_angle",
    "leg_mass",
    "hip_mass",
    "com_distance",
    "radius_of_gyration",
    "static_friction",
    "coulomb_friction",
    "contact_stiffness",
    "contact_damping",
    "bristle_stiffness",
    "bristle_damping",
    "stribeck_velocity",
    "min_inner_leg_angle",
    "sign_smoothing",
    "gravity",
)
#: Packed after the fields: the cosines and sines of the two constant angles, which every RHS and Jacobian call
#: needs (taken once per parameter set here instead of four times per call: ~4 % of an integrator step).
DERIVED_FIELDS: tuple[str, ...] = ("cos_ramp_angle", "sin_ramp_angle", "cos_foot_offset", "sin_foot_offset")
P = {name: i for i, name in enumerate(ARRAY_FIELDS + DERIVED_FIELDS)}  # index of each entry in as_array()

# Allowed ranges: (low, high, low inclusive?) — a physical walker, generously bounded.
_RANGES: dict[str, tuple[float, float, bool]] = {
    "leg_length": (0.0, 5.0, False),
    "foot_radius": (0.0, 5.0, False),
    "foot_offset": (-math.pi / 2, math.pi / 2, True),
    "ramp_angle": (-math.radians(30.0), math.radians(30.0), True),
    "leg_mass": (0.0, 1e4, False),
    "hip_mass": (0.0, 1e4, True),
    "com_distance": (0.0, math.inf, True),
    "radius_of_gyration": (0.0, math.inf, True),
    "static_friction": (0.0, 10.0, False),
    "coulomb_friction": (0.0, 10.0, False),
    "contact_stiffness": (0.0, math.inf, False),
    "contact_damping": (0.0, math.inf, True),
    "bristle_stiffness": (0.0, math.inf, False),
    "bristle_damping": (0.0, math.inf, True),
    "stribeck_velocity": (0.0, math.inf, False),
    "min_inner_leg_angle": (0.0, math.pi, True),
    "sign_smoothing": (0.0, math.inf, False),
    "gravity": (0.0, 100.0, False),
}

STATE_NAMES_HUNT_CROSSLEY = (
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
)
STATE_NAMES_IMPACT = ("theta_stance", "theta_swing", "theta_stance_dot", "theta_swing_dot")


def parameter_ranges() -> dict[str, tuple[float, float, bool]]:
    """The allowed range of every numeric field: (low, high, low_inclusive)."""
    return dict(_RANGES)


def validate(p: WalkerParams) -> None:
    """Raise :class:`ParameterError` naming the first field outside its range."""
    for name, (low, high, low_inclusive) in _RANGES.items():
        value = getattr(p, name)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(name, f"must be a number, got {value!r}")
        if not math.isfinite(value) and high != math.inf:
            raise ParameterError(name, f"must be finite, got {value}")
        if math.isnan(value):
            raise ParameterError(name, "must not be NaN")
        too_low = value < low if low_inclusive else value <= low
        if too_low or value > high:
            bracket = "[" if low_inclusive else "("
            raise ParameterError(name, f"{value} is outside the allowed range {bracket}{low}, {high}]")
    if p.com_distance > p.leg_length:
        raise ParameterError(
            "com_distance", f"b = {p.com_distance} m must not exceed the leg length l = {p.leg_length} m"
        )
    if p.coulomb_friction > p.static_friction:
        raise ParameterError(
            "coulomb_friction", f"mu_c = {p.coulomb_friction} must not exceed mu_s = {p.static_friction}"
        )
    if p.foot_radius > p.leg_length:
        raise ParameterError(
            "foot_radius", f"rho = {p.foot_radius} m must not exceed the leg length l = {p.leg_length} m"
        )
    for spec in MODEL_SPECS.values():
        value = getattr(p, spec.initial_state_field)
        if value is not None:
            check_state(value, spec.state_size, spec.initial_state_field)


def check_state(state: Sequence[float] | np.ndarray, expected_length: int, name: str = "initial_state") -> np.ndarray:
    """Return ``state`` as a float array, or raise ParameterError naming ``name``."""
    try:
        arr = np.asarray(state, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ParameterError(name, f"must be a sequence of numbers ({exc})") from None
    if arr.size != expected_length:
        raise ParameterError(name, f"must have {expected_length} elements, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(name, "must contain only finite numbers")
    return arr


# Loading ---------------------------------------------------------------------------------


def bundled_names() -> list[str]:
    """Names of the parameter files shipped with the package (e.g. ``table5_1``)."""
    folder = resources.files("walker_sim") / "params"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".yaml"))


def check_model_state(state: Sequence[float] | np.ndarray, model: str, name: str = "initial_state") -> np.ndarray:
    """:func:`check_state` for ``model``'s state size (:data:`walker_sim.names.MODEL_SPECS`)."""
    return check_state(state, model_spec(model).state_size, name)


def _read_yaml(name_or_path: str | Path) -> tuple[dict[str, Any], str]:
    text_path = Path(name_or_path)
    if text_path.suffix in (".yaml", ".yml") or text_path.exists():
        if not text_path.is_file():
            raise ParameterError("params", f"parameter file {str(text_path)!r} does not exist")
        raw = text_path.read_text()
        name = text_path.stem
    else:
        resource = resources.files("walker_sim") / "params" / f"{name_or_path}.yaml"
        if not resource.is_file():
            raise ParameterError(
                "params",
                f"unknown parameter set {str(name_or_path)!r}; bundled sets: {', '.join(bundled_names())}, "
                "or give a path to a .yaml file",
            )
        raw = resource.read_text()
        name = str(name_or_path)
    try:
        data = yaml.safe_load(raw)
    except yaml.YAMLError as exc:
        raise ParameterError("params", f"{name}: not valid YAML ({exc})") from None
    if not isinstance(data, dict):
        raise ParameterError("params", f"{name}: expected a mapping of parameter names to values")
    return data, name


def _yaml_number(value: Any) -> Any:
    """PyYAML (YAML 1.1) reads '9.3920e5' as a string; accept such numbers, and lists of them."""
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    if isinstance(value, list):
        return [_yaml_number(v) for v in value]
    return value


def params_from_mapping(data: Mapping[str, Any], name: str = "custom") -> WalkerParams:
    """Build parameters from a mapping (YAML keys; ``*_deg`` keys are degrees)."""
    known = {f.name for f in dataclasses.fields(WalkerParams)}
    kwargs: dict[str, Any] = {"name": name}
    for key, value in data.items():
        if key in ("provenance", "description", "basin_com_distances", "source", "walker_width"):
            continue
        target = key[:-4] if key.endswith("_deg") else key
        value = _yaml_number(value)
        if target not in known:
            raise ParameterError(key, f"unknown parameter (known: {', '.join(sorted(known))})")
        if key.endswith("_deg"):
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                raise ParameterError(key, f"must be a number of degrees, got {value!r}")
            value = math.radians(value)
        if target == "initial_state_from":
            if not isinstance(value, str):
                raise ParameterError(key, f"must be the name of a parameter set, got {value!r}")
        elif target.startswith("initial_state") and value is not None:
            model = next(m for m in MODEL_SPECS.values() if m.initial_state_field == target).name
            value = tuple(float(v) for v in check_model_state(value, model, target))
        kwargs[target] = value
    if "bristle_stiffness" in kwargs and "bristle_damping" not in kwargs:
        kwargs["bristle_damping"] = 2.0 * math.sqrt(kwargs["bristle_stiffness"])  # Table 5.1: sigma_1 = 2 sqrt(sigma_0)
    kwargs["provenance"] = dict(data.get("provenance") or {})
    missing = [
        f.name
        for f in dataclasses.fields(WalkerParams)
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING and f.name not in kwargs
    ]
    if missing:
        raise ParameterError(missing[0], "is required")
    try:
        return WalkerParams(**kwargs)
    except TypeError as exc:
        raise ParameterError("params", str(exc)) from None


def load_params(name_or_path: str | Path, **overrides: Any) -> WalkerParams:
    """Load a bundled parameter set by name (``table5_1``, ``trial_L4``, ...) or a YAML path.

    ``overrides`` replace fields after loading (SI units) and are validated too.
    """
    data, name = _read_yaml(name_or_path)
    params = params_from_mapping(data, name)
    return params.replace(**overrides) if overrides else params


def basin_com_distances(name_or_path: str | Path = "table5_5") -> list[float]:
    """The centre-of-mass positions b of Table 5.6 (m), stored with Table 5.5."""
    data, _ = _read_yaml(name_or_path)
    return [float(v) for v in data.get("basin_com_distances", [])]
