"""Parameter sets: every bundled file loads, OCR readings are consistent with the thesis's physics,
bad input is refused with the field named."""

import math

import numpy as np
import pytest

from walker_sim.params import ParameterError, bundled_names, check_state, load_params


def test_all_bundled_sets_load():
    names = bundled_names()
    for expected in ("table5_1", "table5_5", "table5_7", "hm2l", *(f"trial_L{i}" for i in range(1, 7))):
        assert expected in names
    for name in names:
        p = load_params(name)
        assert p.provenance, f"{name} has no provenance block"


def test_trials_follow_table_5_3():
    b = [0.1356, 0.1547, 0.1739, 0.1930, 0.2122, 0.2313]
    rg = [0.1192, 0.1112, 0.1077, 0.1067, 0.1091, 0.1146]
    for i in range(6):
        p = load_params(f"trial_L{i + 1}")
        assert p.com_distance == pytest.approx(b[i])
        assert p.radius_of_gyration == pytest.approx(rg[i])
        # Table 5.3 prints b/l
        assert p.com_distance / p.leg_length == pytest.approx(
            [0.3272, 0.3734, 0.4196, 0.4658, 0.5121, 0.5583][i], abs=2e-4
        )
    assert load_params("trial_L4").as_array().tolist() == load_params("table5_1").as_array().tolist()


def test_static_deflection_matches_the_stance_foot_of_ic_5_1():
    # (5.3): the resolved k_s must give the penetration of the stance foot in (5.1)
    p = load_params("table5_1")
    q = np.array(p.initial_state_hunt_crossley)
    theta2 = q[3]
    penetration = p.leg_length * math.cos(theta2) - p.foot_radius * (math.cos(theta2) - 1.0) - q[1]
    assert p.static_deflection() == pytest.approx(penetration, rel=0.02)
    # and the swing foot's bristle is saturated at mu_c / sigma_0 (sliding at lift-off)
    assert q[8] == pytest.approx(p.coulomb_friction / p.bristle_stiffness, rel=1e-3)


def test_human_like_walker_masses():
    p = load_params("table5_7")
    assert p.total_mass == pytest.approx(80.0, rel=1e-3)
    assert p.com_distance / p.leg_length == pytest.approx(0.439, rel=1e-4)


@pytest.mark.parametrize(
    "field,value,fragment",
    [
        ("leg_mass", -1.0, "leg_mass"),
        ("foot_radius", 0.0, "foot_radius"),
        ("com_distance", 0.5, "com_distance"),
        ("coulomb_friction", 0.5, "coulomb_friction"),
        ("contact_stiffness", float("nan"), "contact_stiffness"),
    ],
)
def test_out_of_range_parameters_name_the_field(field, value, fragment):
    with pytest.raises(ParameterError) as info:
        load_params("table5_1", **{field: value})
    assert info.value.field_name == field
    assert fragment in str(info.value)


def test_unknown_file_and_wrong_state_length(tmp_path):
    with pytest.raises(ParameterError, match="unknown parameter set 'nope'"):
        load_params("nope")
    with pytest.raises(ParameterError, match="does not exist"):
        load_params(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "leg_length: 0.4\nfoot_radius: 0.08\nfoot_offset_deg: 0\nramp_angle_deg: 2\nleg_mass: 5\n"
        "hip_mass: 1\ncom_distance: 0.2\nradius_of_gyration: 0.1\ninitial_state_impact: [1, 2, 3]\n"
    )
    with pytest.raises(ParameterError, match="initial_state_impact: must have 4 elements, got 3"):
        load_params(bad)
    with pytest.raises(ParameterError, match="initial_state: must have 10 elements"):
        check_state([0.0] * 9, 10)
    typo = tmp_path / "typo.yaml"
    typo.write_text("leg_lenght: 0.4\n")
    with pytest.raises(ParameterError, match="leg_lenght: unknown parameter"):
        load_params(typo)


def test_the_packed_parameters_carry_the_constant_angles_trigonometry():
    """as_array(): the fields in ARRAY_FIELDS order, then cos/sin of the ramp angle and of the foot offset (the
    compiled model reads them instead of taking them per call)."""
    from walker_sim.params import ARRAY_FIELDS, DERIVED_FIELDS, P

    p = load_params("table5_1", foot_offset=0.05, ramp_angle=0.06)
    packed = p.as_array()
    assert len(packed) == len(ARRAY_FIELDS) + len(DERIVED_FIELDS)
    for name in ARRAY_FIELDS:
        assert packed[P[name]] == float(getattr(p, name))
    assert packed[P["cos_ramp_angle"]] == math.cos(0.06) and packed[P["sin_ramp_angle"]] == math.sin(0.06)
    assert packed[P["cos_foot_offset"]] == math.cos(0.05) and packed[P["sin_foot_offset"]] == math.sin(0.05)
