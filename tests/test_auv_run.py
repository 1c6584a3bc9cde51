"""The whole stack in one command (`auv run`): plant, autopilot (MAVLink) and ground station as
three processes; a YAML mission with a beacon outage and a depth dropout burst is uploaded,
armed, flown to the end; metrics, plots and the tlog are written."""
from __future__ import annotations

import json

import psutil
from pymavlink import mavutil

from hil.run import main as auv_run
from tests.conftest import ROOT


def test_auv_run_flies_a_yaml_mission_with_a_beacon_outage_to_the_end(tmp_path):
    me = psutil.Process()
    before = {p.pid for p in me.children(recursive=True)}
    rc = auv_run([str(ROOT / "configs" / "missions" / "short_box.yaml"), "--out", str(tmp_path),
                  "--timeout", "240"])
    assert rc == 0, (tmp_path / "ground.log").read_text()[-2000:]
    m = json.loads((tmp_path / "metrics.json").read_text())
    summ = json.loads((tmp_path / "ground" / "summary.json").read_text())
    events = [e["kind"] for e in m["hil"]["plant"]["events"]]
    assert events == ["beacon_outage", "beacon_outage", "sensor_dropout", "sensor_dropout"]
    assert summ["items_reached"] == [1, 2, 3, 4, 5]                 # every item of the mission
    assert m["rms_pos_error_m"] < 4.0                                # bounded tracking error
    assert m["est_rms_horiz_error_m"] < 1.5                          # through the outage
    assert m["max_abs_roll_rad_after_settle"] < 1.0                  # no capsize
    log = mavutil.mavlink_connection(str(tmp_path / "ground" / "ground.tlog"))
    kinds = set()
    while (msg := log.recv_match()) is not None:
        kinds.add(msg.get_type())
    assert {"HEARTBEAT", "ATTITUDE", "MISSION_ITEM_REACHED"} <= kinds
    for png in ("closed_loop.png", "ground/track.png", "ground/depth.png"):
        assert (tmp_path / png).stat().st_size > 10_000
    assert {p.pid for p in me.children(recursive=True)} <= before   # nothing left running
