"""The parameter table of the simulator node ``walker_sim`` (:class:`walker_ros.param_table.NodeSpec`).

Light on purpose (no rclpy, no physics core): ``walker-sim --help``, the docs and the params-file test read it.
"""

from __future__ import annotations

import math

from walker_ros.param_table import (
    AT_ONCE,
    BOOL,
    DOUBLE,
    DOUBLE_ARRAY,
    INTEGER,
    NEXT_RESET,
    STRING,
    NodeSpec,
    Param,
    launch,
)
from walker_sim.names import IMPACT_VARIANTS, MODELS
from walker_sim.params import ARRAY_FIELDS, parameter_ranges


def _walker_overrides() -> tuple[Param, ...]:
    ranges = parameter_ranges()
    rows = []
    for name in ARRAY_FIELDS:
        low, high, _ = ranges.get(name, (-math.inf, math.inf, True))
        rows.append(
            Param(
                f"walker.{name}",
                DOUBLE,
                None,
                f"override of the parameter set's {name} (SI units, rad; unset/NaN = the set's value); "
                f"allowed {low:g} .. {high:g}",
                applies=NEXT_RESET,
            )
        )
    return tuple(rows)


SPEC = NodeSpec(
    name="walker_sim",
    executables=("walker-sim", "ros2 run walker_sim sim"),
    summary="The walker model behind the rig's topics: sensor samples, ground truth, steps, trial events, /clock "
    "and /diagnostics; the reset service walker/reset.",
    params=(
        Param(
            "params",
            STRING,
            "table5_1",
            "bundled parameter set name (table5_1, trial_L1..L6, table5_5, table5_7, hm2l) or a YAML path",
            applies=NEXT_RESET,
        ),
        Param(
            "model",
            STRING,
            "hunt_crossley",
            "walker model: hunt_crossley (proposed model) or impact",
            choices=MODELS,
            applies=NEXT_RESET,
        ),
        Param(
            "impact_variant",
            STRING,
            "thesis",
            "impact map of the impact model (docs/physics.md)",
            choices=IMPACT_VARIANTS,
            applies=NEXT_RESET,
        ),
        Param(
            "initial_state",
            DOUBLE_ARRAY,
            None,
            "initial state (10 values for hunt_crossley, 4 for impact); "
            "unset = the parameter set's own gait: its (5.1)/(5.2), or a heel strike on its limit cycle by "
            "continuation from table5_1",
            applies=NEXT_RESET,
        ),
        Param(
            "sample_rate", DOUBLE, 1000.0, "sensor sample rate", unit="Hz", range=(10.0, 20000.0), applies=NEXT_RESET
        ),
        Param(
            "real_time",
            BOOL,
            True,
            "pace publication to wall time; false = as fast as possible with /clock",
            applies=AT_ONCE,
        ),
        Param(
            "rate_factor",
            DOUBLE,
            1.0,
            "simulated seconds per wall second in real-time mode",
            range=(0.01, 100.0),
            applies=AT_ONCE,
        ),
        Param(
            "duration",
            DOUBLE,
            0.0,
            "simulated time to run (0 = until stopped); then the node exits 0 unless exit_on_end is false",
            unit="s",
            range=(0.0, 1e7),
            applies=AT_ONCE,
        ),
        Param(
            "exit_on_end",
            BOOL,
            True,
            "with a duration: exit (status 0) when the trial ends (finished or fell); "
            "false = stay up (reset service, /diagnostics) until stopped",
            applies=AT_ONCE,
        ),
        Param("publish_ground_truth", BOOL, True, "publish walker/ground_truth/*", applies=AT_ONCE),
        Param(
            "encoder_counts_per_rev",
            INTEGER,
            7200,
            "encoder resolution",
            unit="counts/rev",
            range=(1, 10_000_000),
            applies=AT_ONCE,
        ),
        Param(
            "accel_noise_std",
            DOUBLE,
            0.05,
            "accelerometer noise per axis",
            unit="m/s^2",
            range=(0.0, 100.0),
            applies=AT_ONCE,
        ),
        Param(
            "accel_range_g", DOUBLE, 50.0, "accelerometer range, +- g", unit="g", range=(0.1, 10000.0), applies=AT_ONCE
        ),
        Param(
            "accel_mount_distance",
            DOUBLE,
            0.10,
            "accelerometer distance from the hip along leg 1",
            unit="m",
            range=(0.0, 5.0),
            applies=AT_ONCE,
        ),
        Param(
            "inclinometer_noise_std_deg",
            DOUBLE,
            0.1,
            "inclinometer noise",
            unit="deg",
            range=(0.0, 90.0),
            applies=AT_ONCE,
        ),
        Param("seed", INTEGER, 0, "sensor-noise random seed (-1 = random)", range=(-1, 2**31 - 1), applies=NEXT_RESET),
        *_walker_overrides(),
        Param(
            "wait_for_subscribers",
            INTEGER,
            0,
            "before the trial starts, wait until this many nodes subscribe "
            "to the encoders and the accelerometer (0 = start at once), so they see the trial from its first "
            "sample",
            unit="nodes",
            range=(0, 100),
        ),
        Param("wait_timeout", DOUBLE, 30.0, "longest wait for those subscribers", unit="s", range=(0.0, 3600.0)),
        Param(
            "heel_strike_timeout",
            DOUBLE,
            3.0,
            "no heel strike for this long = the walker stopped",
            unit="s",
            range=(0.1, 1000.0),
            applies=NEXT_RESET,
        ),
    ),
)


def main(argv: list[str] | None = None) -> int:
    """The console script: ``--help`` from :data:`SPEC` alone, else
    :func:`walker_sim.nodes.sim_node.main`."""
    return launch(SPEC, "walker_sim.nodes.sim_node", argv)
