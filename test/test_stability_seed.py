"""Seeding a stability study from a trial bag's metadata or from a parameter set (walker_analysis.stability.seed)."""

import math

import numpy as np
import pytest

from walker_analysis.stability.seed import SeedError, seed_from_bag, seed_from_params, settle
from walker_daq.bags.metadata import CUSTOM_DATA_KEY, TrialMetadata
from walker_daq.bags.writer import BagWriter
from walker_ros import contract as C
from walker_sim.params import load_params


def _trial_bag(path, meta: TrialMetadata | None):
    with BagWriter(path) as writer:
        writer.add_topic(C.ENCODERS.bag_name, 'sensor_msgs/msg/JointState')
        if meta is not None:
            writer.set_custom_data(CUSTOM_DATA_KEY, meta.to_json())
    return path


def test_parameter_set_seed_uses_its_thesis_initial_condition():
    seed = seed_from_params('table5_1')
    params = load_params('table5_1')
    assert seed.model == 'hunt_crossley' and seed.state.shape == (10,)
    np.testing.assert_array_equal(seed.state, params.initial_state_hunt_crossley)
    impact = seed_from_params('table5_1', model='impact')
    assert impact.state.shape == (4,)


@pytest.mark.parametrize(
    'kwargs, words',
    [
        ({'model': 'rimless'}, 'model must be one of'),
        ({'state': [0.1, 0.2]}, 'state'),
        ({'params': 'no_such_set'}, 'no_such_set'),
    ],
)
def test_bad_seed_input_names_what_is_wrong(kwargs, words):
    args = {'params': 'table5_1', **kwargs}
    with pytest.raises(SeedError, match=words):
        seed_from_params(**args)


def test_bag_seed_takes_parameters_model_and_state_from_the_trial_metadata(tmp_path):
    meta = TrialMetadata(trial_label='L#4', source='simulation')
    meta.set_params('trial_L4', com_distance=0.11)
    state = list(load_params('trial_L4').initial_state_hunt_crossley)
    state[2] -= 0.01
    meta.simulation = {'model': 'hunt_crossley', 'initial_state': state}
    seed = seed_from_bag(_trial_bag(tmp_path / 'trial', meta))
    assert seed.label == 'L#4' and seed.params.com_distance == pytest.approx(0.11)
    np.testing.assert_allclose(seed.state, state)
    assert seed.notes == ()


def test_rig_bag_seed_falls_back_to_the_parameter_sets_initial_condition(tmp_path):
    meta = TrialMetadata(trial_label='L#2', source='rig')
    meta.set_params('trial_L2')
    seed = seed_from_bag(_trial_bag(tmp_path / 'rig', meta))
    np.testing.assert_array_equal(seed.state, load_params('trial_L2').initial_state_hunt_crossley)
    assert any('initial condition' in n for n in seed.notes)


def test_bag_without_metadata_or_with_inconsistent_metadata_is_refused(tmp_path):
    with pytest.raises(SeedError, match='no trial metadata'):
        seed_from_bag(_trial_bag(tmp_path / 'bare', None))
    meta = TrialMetadata(trial_label='L#4')
    meta.set_params('trial_L4')
    meta.ramp_angle = meta.ramp_angle + math.radians(1.0)
    with pytest.raises(SeedError, match='ramp_angle'):
        seed_from_bag(_trial_bag(tmp_path / 'ramp', meta))
    meta = TrialMetadata(trial_label='L#4')
    meta.set_params('trial_L4')
    meta.simulation = {'model': 'hunt_crossley', 'initial_state': [0.0, 0.4]}
    with pytest.raises(SeedError, match='2 values'):
        seed_from_bag(_trial_bag(tmp_path / 'state', meta))


def test_settle_lands_on_a_heel_strike_and_a_falling_start_is_a_typed_error():
    seed = seed_from_params('table5_1')
    settled = settle(seed, steps=4)
    assert settled.support is not None and settled.support[1]  # double support at the heel strike
    assert settled.state[0] == 0.0  # translation-invariant x reset
    # thrown backwards: the walker cannot start walking
    state = seed.state.copy()
    state[6:8] = [+3.0, +3.0]
    with pytest.raises(SeedError, match='fell at step'):
        settle(seed_from_params('table5_1', state=state), steps=4)
