"""Shared pytest set-up of the walker testbed tests.

* ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST is forced for the whole session (and
  ROS_STATIC_PEERS removed), so no test ever talks DDS beyond this host.
* ``ros_domain_id``: a ROS_DOMAIN_ID for one test, distinct from the ids of the
  tests running at the same time in other pytest-xdist workers, also written to
  os.environ so that node subprocesses inherit it.
* ``ros_node``: start a node subprocess (see ros_helpers.start_node) that is
  stopped with SIGINT at teardown; when the test fails, the nodes' stdout and
  stderr are added to the report.
* ``rclpy_context``: an rclpy Context of the test's own, on its domain id.
* Markers (pytest.ini): every test is ``unit``, ``dds`` or ``slow``. ``dds``: it uses one of the DDS
  fixtures (``ros_node``, ``rclpy_context``, ``ros_domain_id``) or says ``@pytest.mark.dds``; ``slow``: it says
  ``@pytest.mark.slow`` or is listed in SLOW below (measured: over ~5 s on the 2-core CI machine); the rest is
  ``unit``. ``make test-unit`` runs ``-m unit`` (under a minute), ``make test`` everything.

Domain ids: the pool 0..101 without 0 (everybody's default) and 17 (the
default of `make run`) is cut into one slice per xdist worker
(PYTEST_XDIST_WORKER / PYTEST_XDIST_WORKER_COUNT); a worker cycles through its
slice. The slices are rotated by an offset derived from the xdist test-run id
(the same in all workers of one run; random without xdist, or set
WALKER_TEST_DOMAIN_OFFSET), so two test runs on one host rarely share ids.
Tests should still use unique topic names (``unique_name``) so that a clash
with another run cannot make them pass or fail.
"""

import itertools
import os
import random
import sys
import uuid
import zlib
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

import ros_helpers  # noqa: E402

# Before anything in the test modules can initialise rclpy.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_STATIC_PEERS', None)

DOMAIN_ID_MAX = 101
DOMAIN_POOL = [d for d in range(DOMAIN_ID_MAX + 1) if d not in (0, 17)]


def _worker_index_and_count():
    worker = os.environ.get('PYTEST_XDIST_WORKER', '')
    index = int(worker[2:]) if worker.startswith('gw') and worker[2:].isdigit() else 0
    count = int(os.environ.get('PYTEST_XDIST_WORKER_COUNT') or 1)
    return index, count


def _pool_offset():
    explicit = os.environ.get('WALKER_TEST_DOMAIN_OFFSET')
    if explicit:
        return int(explicit) % len(DOMAIN_POOL)
    run_id = os.environ.get('PYTEST_XDIST_TESTRUNUID')
    if run_id:
        return zlib.crc32(run_id.encode()) % len(DOMAIN_POOL)
    return random.SystemRandom().randrange(len(DOMAIN_POOL))


def domain_slice(index, count, offset=0):
    """Domain ids of xdist worker ``index`` of ``count``: disjoint slices of DOMAIN_POOL."""
    size = len(DOMAIN_POOL) // count
    if size < 2:
        raise pytest.UsageError(
            'too many xdist workers (%d) for distinct ROS domain ids; use -n %d or less'
            % (count, len(DOMAIN_POOL) // 2)
        )
    return [DOMAIN_POOL[(offset + index * size + j) % len(DOMAIN_POOL)] for j in range(size)]


_POOL_OFFSET = _pool_offset()


def worker_domain_ids():
    """The domain ids this process (xdist worker) may use; disjoint between workers."""
    index, count = _worker_index_and_count()
    return domain_slice(index, count, _POOL_OFFSET)


_WORKER_DOMAINS = worker_domain_ids()
# First id of the slice: session default for tests that do not ask for one.
SESSION_DOMAIN_ID = _WORKER_DOMAINS[0]
_domain_cycle = itertools.cycle(_WORKER_DOMAINS[1:])
os.environ['ROS_DOMAIN_ID'] = str(SESSION_DOMAIN_ID)


@pytest.fixture(scope='session', autouse=True)
def _ros_localhost_only():
    """Keep DDS discovery on localhost for the whole session."""
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.pop('ROS_STATIC_PEERS', None)
    os.environ.setdefault('ROS_DOMAIN_ID', str(SESSION_DOMAIN_ID))
    yield


@pytest.fixture
def ros_domain_id():
    """A ROS_DOMAIN_ID of this test's own (int), also set in os.environ."""
    domain_id = next(_domain_cycle)
    previous = os.environ.get('ROS_DOMAIN_ID')
    os.environ['ROS_DOMAIN_ID'] = str(domain_id)
    try:
        yield domain_id
    finally:
        if previous is None:
            os.environ.pop('ROS_DOMAIN_ID', None)
        else:
            os.environ['ROS_DOMAIN_ID'] = previous


@pytest.fixture
def unique_name(request):
    """A name unique to this test run, usable as a ROS topic/node name component."""
    return 't%s_%s' % (os.getpid(), uuid.uuid4().hex[:10])


@pytest.fixture
def ros_node(request, ros_domain_id):
    """Factory: ``ros_node(cmd_list, name=None, extra_env=None)`` -> ros_helpers.NodeProcess.

    The process runs on the test's domain id and is stopped with SIGINT (then
    killed after a timeout) at teardown.
    """
    nodes = []
    request.node._walker_nodes = nodes

    def start(cmd, name=None, extra_env=None, cwd=None):
        node = ros_helpers.start_node(cmd, name=name, extra_env=extra_env, cwd=cwd)
        nodes.append(node)
        return node

    yield start
    for node in reversed(nodes):
        node.stop()


@pytest.fixture
def rclpy_context(ros_domain_id):
    """An initialised rclpy Context of the test's own, on the test's domain id."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    context = rclpy.Context()
    rclpy.init(
        context=context, domain_id=ros_domain_id, signal_handler_options=SignalHandlerOptions.NO
    )  # leave pytest's Ctrl-C alone
    try:
        yield context
    finally:
        context.try_shutdown()


DDS_FIXTURES = frozenset({'ros_node', 'rclpy_context', 'ros_domain_id'})
# Tests whose (module-scope) fixtures start ROS nodes without the fixtures above: module -> test names.
DDS = {
    'test_bag_replay.py': {'test_simulated_trial_is_self_describing'},
}
# Tests without DDS that are not fast: over ~1.3 s each, or behind a module fixture of several seconds
# (pytest --durations=80 -m unit on the 2-core machine with other work running, load 9-12, 2026-12-17: 418
# tests in 1075 s before this list; 329 in 119 s wall / 48 s CPU after its first version). module -> test function names, or '*' for the whole module (numerical studies).
# Kept here rather than as decorators in modules other people own. The unit layer that is left runs in
# under a minute (make test-unit).
SLOW = {
    'test_continuation_robust.py': '*',
    'test_momentum.py': '*',
    'test_lyapunov.py': '*',
    'test_measured.py': '*',
    'test_postprocess.py': '*',
    'test_postprocess_rig.py': '*',
    'test_report.py': '*',
    'test_stability_cycle.py': '*',
    'test_stability_impact.py': '*',
    'test_thesis_gait.py': '*',
    'test_cli.py': '*',
    'test_runner.py': '*',
    'test_equations_of_motion.py': '*',
    'test_launch.py': '*',
    'test_cli_interrupt.py': '*',
    'test_basin.py': {
        'test_edge_agrees_with_a_900_cell_map',
        'test_edge_algorithm_traces_the_thesis_test_curve',
        'test_stance_adjustment_keeps_the_contact_forces',
        'test_sweep_figures_from_results',
        'test_sweep_runs_through_the_runner_and_resumes',
        'test_grid_comparison_of_the_basin_command',
        'test_first_edge_point_on_the_model',
        'test_oracle_outcomes',
        'test_cycle_on_the_section',
        'test_edge_keeps_every_tongue_as_wide_as_the_arm',
        'test_backtracking_protocol_on_a_comb_of_notches',
        'test_edge_keeps_tongues_wider_than_the_arm',
    },
    'test_bag_corruption.py': {
        'test_fuzz_damage_is_reported_and_counts_equal_delivered',
        'test_postprocess_goes_on_past_damaged_and_unreadable_trials',
    },
    'test_daq_accounting.py': {'test_lost_is_expected_minus_delivered_over_many_stalls'},
    'test_bag_cli.py': {
        'test_export_npz_and_mat',
        'test_import_legacy_mat_both_layouts',
        'test_console_scripts_and_ros2_run_executables_are_declared',
    },
    'test_bag_io.py': {
        'test_file_size_limit_in_a_real_process',
        'test_truncated_mcap_reads_up_to_the_damage_at_any_offset',
        'test_writer_memory_is_bounded',
        'test_malformed_sqlite_is_read_with_a_warning_and_salvaged_by_repair',
    },
    'test_daq_emulated.py': {
        'test_quanser_api_is_imported_lazily_and_its_absence_says_what_to_install',
        'test_stuck_channels_are_reported_and_samples_keep_flowing',
        'test_inclinometer_calibration_on_a_standing_walker_reads_half_alpha',
        'test_encoder_calibration_with_the_feet_locked',
    },
    'test_gait_analysis.py': {'test_accuracy_over_100_steps', 'test_other_trials_after_the_start_transient'},
    'test_invariants.py': {'test_energy_is_conserved_in_free_flight'},
}


def _listed(table, module, name):
    entry = table.get(module, ())
    return entry == '*' or name in entry


def pytest_collection_modifyitems(config, items):
    for item in items:
        module = item.path.name
        name = getattr(item, 'originalname', None) or item.name
        if (
            DDS_FIXTURES & set(getattr(item, 'fixturenames', ()))
            or item.get_closest_marker('dds')
            or _listed(DDS, module, name)
        ):
            item.add_marker(pytest.mark.dds)
        elif item.get_closest_marker('slow') or _listed(SLOW, module, name):
            item.add_marker(pytest.mark.slow)
        else:
            item.add_marker(pytest.mark.unit)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    nodes = getattr(item, '_walker_nodes', None)
    if nodes and report.failed:
        for node in nodes:
            report.sections.append(('node %s (%s)' % (node.name, report.when), node.describe()))
