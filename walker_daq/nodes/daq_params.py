"""The parameter table of the DAQ node ``walker_daq`` (no rclpy, no Quanser API)."""

from __future__ import annotations

from walker_ros.param_table import AT_ONCE, BOOL, DOUBLE, INTEGER, STRING, STRING_ARRAY, NodeSpec, Param, launch
from walker_sim.names import MODELS

SOURCES = ("hardware", "emulated", "bag")
POLICIES = ("recover", "stop")  # walker_daq.rig.acquisition.POLICIES (test/test_param_tables.py)

SPEC = NodeSpec(
    name="walker_daq",
    executables=("walker-daq", "ros2 run walker_daq daq"),
    summary="The HM2L rig's Quanser Q8 (or its emulation, or a recorded trial) on the simulator's sensor topics, "
    "with trial events, /diagnostics and the calibration services.",
    params=(
        Param(
            "source",
            STRING,
            "hardware",
            "hardware (Quanser HIL API), emulated (emulated Q8 driven by the walker model) or bag (recorded trial)",
            choices=SOURCES,
        ),
        Param(
            "config",
            STRING,
            "",
            "rig configuration YAML (empty: the bundled HM2L/Q8 file walker_daq/config/hm2l_q8.yaml)",
        ),
        Param(
            "calibration_file",
            STRING,
            "walker_daq_calibration.yaml",
            "calibration YAML written by the "
            "calibration services (store it with the trial); read at start for the inclinometer offset",
        ),
        Param("load_calibration", BOOL, True, "start with the inclinometer offset of calibration_file when it exists"),
        Param(
            "fault_policy",
            STRING,
            "recover",
            "board lost mid-trial: recover (re-open with back-off) or stop (close and exit 1)",
            choices=POLICIES,
        ),
        Param(
            "duration",
            DOUBLE,
            0.0,
            "acquisition time (0 = until stopped); then the node exits 0 unless exit_on_end is false",
            unit="s",
            range=(0.0, 1e7),
            applies=AT_ONCE,
        ),
        Param(
            "exit_on_end",
            BOOL,
            True,
            "exit (status 0) when the acquisition finishes (duration reached); "
            "false = stay up (services, /diagnostics) until stopped",
        ),
        Param("bag", STRING, "", "bag to replay (source bag): directory or .mcap/.db3 file"),
        Param(
            "bag_rate_factor",
            DOUBLE,
            1.0,
            "source bag: bag seconds per wall second (0 = as fast as possible)",
            range=(0.0, 1000.0),
        ),
        Param("bag_loop", BOOL, False, "source bag: start again at the end"),
        Param(
            "bag_restamp",
            BOOL,
            True,
            "source bag: shift the header stamps so that the trial plays as if live (false: recorded bytes)",
        ),
        Param(
            "wait_for_subscribers",
            INTEGER,
            0,
            "before the acquisition starts (the board's open), wait until this many nodes subscribe to the "
            "encoders and the accelerometer (0 = start at once), so they get the trial from its first sample",
            unit="nodes",
            range=(0, 100),
        ),
        Param("wait_timeout", DOUBLE, 30.0, "longest wait for those subscribers", unit="s", range=(0.0, 3600.0)),
        Param(
            "bag_wait_for_subscribers",
            DOUBLE,
            0.0,
            "source bag: hold playback until every sensor topic has a subscriber, at most this long (0 = start at once)",
            unit="s",
            range=(0.0, 3600.0),
        ),
        Param(
            "emulated.scenario",
            STRING,
            "locked:0.5,walk",
            "emulated walker: phases kind[:seconds],... (from "
            "the first board open) with kind walk, stand (double support at +-stand_alpha/2) or locked (feet "
            "together)",
        ),
        Param(
            "emulated.params", STRING, "table5_1", "walker_sim parameter set of the walking walker (name or YAML path)"
        ),
        Param("emulated.model", STRING, "hunt_crossley", "walker model", choices=MODELS),
        Param("emulated.seed", INTEGER, 0, "noise seed (-1 = random)", range=(-1, 2**31 - 1)),
        Param(
            "emulated.faults",
            STRING_ARRAY,
            None,
            "fault schedule (times in s since the first board open), "
            "e.g. -p 'emulated.faults:=[\"absent+1.0\", \"unplug@2.0+0.5\", \"overflow@1.5\", "
            "\"stuck_encoder:1@1.0\", \"stuck_analog:2=10@1.0\", \"stuck_digital:0=1@1.0\"]' (quote the items: "
            "YAML)",
        ),
        Param(
            "emulated.x3m_mount_offset_deg",
            DOUBLE,
            1.5,
            "X3M axis vs leg 1 (what the inclinometer calibration removes)",
            unit="deg",
            range=(-90.0, 90.0),
        ),
        Param(
            "emulated.x3m_period_error_ppm",
            DOUBLE,
            37.0,
            "the X3M's PWM period vs inclinometer.pwm_period_s",
            unit="ppm",
            range=(-1e5, 1e5),
        ),
        Param(
            "emulated.stand_alpha_deg",
            DOUBLE,
            16.0,
            "inner-leg angle of the standing walker",
            unit="deg",
            range=(0.0, 90.0),
        ),
        Param(
            "emulated.truth_log",
            STRING,
            "",
            "write the emulated sensors' ground truth (npz) here at shutdown (empty: none)",
        ),
    ),
)


def main(argv: list[str] | None = None) -> int:
    """The console script: ``--help`` from :data:`SPEC` alone, else
    :func:`walker_daq.nodes.daq_node.main`."""
    return launch(SPEC, "walker_daq.nodes.daq_node", argv)
