"""The topic contract (walker_ros/contract.py) against the table in docs/nodes.md, and its QoS / event helpers."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from walker_ros import contract as C

README = Path(__file__).resolve().parents[1] / "docs" / "nodes.md"  # the topic contract table


def _readme_topic_rows() -> dict[str, dict[str, str]]:
    text = README.read_text(encoding="utf-8")
    section = text.split("## Topic contract", 1)[1].split("\n## ", 1)[0]
    lines = [ln for ln in section.splitlines() if ln.startswith("|")]
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    rows = {}
    for ln in lines[2:]:
        cells = [c.strip() for c in ln.strip("|").split("|")]
        if len(cells) != len(header):  # the services table follows; it has another header
            break
        row = dict(zip(header, cells))
        rows[row["topic"].strip("`")] = row
    return rows


def test_readme_table_lists_exactly_the_contract_topics():
    rows = _readme_topic_rows()
    assert set(rows) == {t.name for t in C.TOPICS}


@pytest.mark.parametrize("topic", C.TOPICS, ids=lambda t: t.name)
def test_readme_row_matches_contract(topic):
    row = _readme_topic_rows()[topic.name]
    assert row["type"].strip("`") == topic.short_type
    frame = row["frame_id"].strip("`")
    assert (frame if frame not in ("-", "(none)") else "") == topic.frame_id
    assert row["QoS (reliability, history depth, durability)"] == topic.qos.describe()


def test_readme_services_are_in_the_contract():
    text = README.read_text(encoding="utf-8").split("## Topic contract", 1)[1].split("\n## ", 1)[0]
    named = set(re.findall(r"^\| `(walker/[a-z_/]+)` \| `([a-z_]+/srv/[A-Za-z]+)`", text, flags=re.M))
    assert named and named <= {(s.name, s.srvtype) for s in C.SERVICES}


def test_names_and_lookup():
    assert C.ENCODERS.bag_name == "/walker/encoders" and C.DIAGNOSTICS.bag_name == "/diagnostics"
    assert C.by_name("walker/events") is C.EVENTS and C.by_name("/walker/events") is C.EVENTS
    assert C.by_name("walker/nothing") is None
    assert len({t.bag_name for t in C.TOPICS}) == len(C.TOPICS)
    assert all(t.msgtype.count("/msg/") == 1 for t in C.TOPICS)
    # the rig and the simulator publish the same three sensor topics, all with the one sensor profile
    assert {t.qos for t in C.SENSOR_TOPICS} == {C.SENSOR_QOS}
    # subscribers that queue more than the publisher offers say so by name
    assert C.ANALYSIS_QUEUE_DEPTH > C.SENSOR_QOS.depth and C.RECORDER_QUEUE_DEPTH > C.SENSOR_QOS.depth
    # the sensor writers keep 5 s for a stalled subscriber; displays keep less, to show the present
    assert C.SENSOR_QOS.depth == 5000 and C.DISPLAY_QUEUE_DEPTH < C.SENSOR_QOS.depth


def test_qos_spec_validates():
    with pytest.raises(ValueError, match="reliability"):
        C.QosSpec("sometimes", 10)
    with pytest.raises(ValueError, match="depth"):
        C.QosSpec(C.RELIABLE, 0)
    deep = C.SENSOR_QOS.with_depth(C.ANALYSIS_QUEUE_DEPTH)
    assert deep.depth == 10000 and deep.reliability == C.SENSOR_QOS.reliability and not deep.latched
    assert C.EVENT_QOS.describe() == "reliable, keep last 100, transient local"


def test_event_detail_round_trip():
    detail = C.event_detail(
        "model impact, parameters table5_1", model="impact", params="table5_1", initial_state=[0.0, 0.41, float("nan")]
    )
    assert json.loads(detail)["model"] == "impact"
    fields = C.parse_event_detail(detail)
    assert fields == {
        "message": "model impact, parameters table5_1",
        "model": "impact",
        "params": "table5_1",
        "initial_state": [0.0, 0.41, None],
    }
    # free text (old bags, other publishers) is kept as the message
    assert C.parse_event_detail("trial restarted") == {"message": "trial restarted"}
    assert C.parse_event_detail("{not json") == {"message": "{not json"}
    assert C.parse_event_detail("") == {"message": ""}


def test_qos_profiles_for_rclpy():
    pytest.importorskip("rclpy")
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

    from walker_ros.qos import from_profile, to_profile

    p = to_profile(C.EVENTS)
    assert (p.reliability, p.durability, p.history, p.depth) == (
        ReliabilityPolicy.RELIABLE,
        DurabilityPolicy.TRANSIENT_LOCAL,
        HistoryPolicy.KEEP_LAST,
        100,
    )
    assert to_profile(C.ENCODERS, depth=C.ANALYSIS_QUEUE_DEPTH).depth == 10000
    for spec in (C.SENSOR_QOS, C.EVENT_QOS, C.LATCHED_QOS, C.QosSpec(C.BEST_EFFORT, 7)):
        assert from_profile(to_profile(spec)) == spec
