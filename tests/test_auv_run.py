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
    assert m["min_depth_m"] > -0.5 and m["final_depth_m"] <= 0.5    # afloat, never out of the water
    log = mavutil.mavlink_connection(str(tmp_path / "ground" / "ground.tlog"))
    kinds = set()
    while (msg := log.recv_match()) is not None:
        kinds.add(msg.get_type())
    assert {"HEARTBEAT", "ATTITUDE", "MISSION_ITEM_REACHED"} <= kinds
    for png in ("closed_loop.png", "ground/track.png", "ground/depth.png"):
        assert (tmp_path / png).stat().st_size > 10_000
    assert {p.pid for p in me.children(recursive=True)} <= before   # nothing left running


# ------------------------------------------------------------------ missions that end afloat

import numpy as np                                                       # noqa: E402
import pytest                                                            # noqa: E402

from vehicle import mission as mi                                        # noqa: E402
from vehicle.geo import ned_to_geodetic                                  # noqa: E402
from vehicle.mission import MissionItem, Origin                          # noqa: E402

PORTO = Origin(41.1450, -8.6750, 0.0)


def porto_items() -> list[MissionItem]:
    """Home, 2 waypoints at 5 and 8 m, a 15 s loiter, RTL (as QGroundControl would plan it)."""
    items = [MissionItem(0, mi.NAV_WAYPOINT, frame=0, lat=PORTO.lat, lon=PORTO.lon, alt=0.0)]
    for n, e, d, cmd, p1 in ((30.0, 0.0, 5.0, mi.NAV_WAYPOINT, 0.0), (30.0, 25.0, 8.0, mi.NAV_WAYPOINT, 0.0),
                             (5.0, 25.0, 8.0, mi.NAV_LOITER_TIME, 15.0)):
        lat, lon, alt = ned_to_geodetic(n, e, d, PORTO)
        items.append(MissionItem(len(items), cmd, frame=mi.FRAME_GLOBAL_RELATIVE_ALT, param1=p1,
                                 lat=float(lat), lon=float(lon), alt=float(alt)))
    items.append(MissionItem(len(items), mi.NAV_RETURN_TO_LAUNCH, frame=2))
    return items


def afloat_after_disarm(out) -> tuple[float, float, float]:
    """(disarm time, deepest and shallowest true depth from the disarm to the end of the run) from
    the plant's history and the ground station's summary (vehicle time)."""
    summ = json.loads((out / "ground" / "summary.json").read_text())
    h = np.load(out / "history.npz")
    t, z = h["t"], h["position"][:, 2]
    t_disarm = summ["disarmed_at_s"] + summ["mission_start_vehicle_s"]   # mission -> vehicle time
    after = t >= t_disarm
    assert t[-1] - t_disarm >= 59.0                                  # the run went on for 60 s
    return t_disarm, float(z[after].max()), float(z[after].min())


def test_harbour_box_launches_afloat_and_ends_afloat(tmp_path):
    """The main job: launched afloat at home, flown with the bounded law, it rises over the
    launch point after RTL and floats for 60 s after the disarm; it never leaves the water by
    more than 0.5 m."""
    rc = auv_run([str(ROOT / "configs" / "missions" / "harbour_box.yaml"), "--out", str(tmp_path),
                  "--timeout", "900"])
    assert rc == 0, (tmp_path / "ground.log").read_text()[-2000:]
    m = json.loads((tmp_path / "metrics.json").read_text())
    summ = json.loads((tmp_path / "ground" / "summary.json").read_text())
    # the last item (RTL) is reached; others may fall in the ground station's link loss
    assert 7 in summ["items_reached"] and set(summ["items_reached"]) <= set(range(1, 8))
    h = np.load(tmp_path / "history.npz")
    assert h["position"][0, 2] < 0.2                                # launched afloat
    _, deepest, shallowest = afloat_after_disarm(tmp_path)
    assert deepest <= 0.5 and shallowest > -0.5
    assert m["min_depth_m"] > -0.5                                  # never out of the water
    assert m["max_abs_roll_rad_after_settle"] < 0.5
    assert m["rms_pos_error_m"] < 3.0


def test_auv_run_flies_a_plan_file(tmp_path):
    """A QGroundControl .plan (home near Porto, 2 waypoints at 5 and 8 m, a loiter, RTL) on the
    field scenario: flown to the end, afloat after."""
    from ground.missions import write_plan
    f = tmp_path / "porto.plan"
    write_plan(f, porto_items(), PORTO)
    out = tmp_path / "run"
    rc = auv_run([str(f), "--out", str(out), "--timeout", "600"])
    assert rc == 0, (out / "ground.log").read_text()[-2000:]
    check_porto_run(out)


def check_porto_run(out) -> None:
    summ = json.loads((out / "ground" / "summary.json").read_text())
    assert summ["items_reached"] == [0, 1, 2, 3]                    # home stripped: 4 items
    assert summ["origin"][:2] == [PORTO.lat, PORTO.lon]
    m = json.loads((out / "metrics.json").read_text())
    assert m["min_depth_m"] > -0.5
    _, deepest, _ = afloat_after_disarm(out)
    assert deepest <= 0.5


def test_mavproxy_joins_auv_run_of_a_waypoints_file_as_a_second_station(tmp_path):
    """``auv run porto.waypoints --gcs udpout:127.0.0.1:P``: MAVProxy listening there (as it
    would for ArduPilot SITL's --out) sees the vehicle, its mode and the mission the built-in
    station uploads, and reads a parameter, while the QGC WPL file is flown to the end."""
    import subprocess
    import sys

    from ground.missions import write_qgc_wpl
    from tests.interop_helpers import free_udp_port
    from tests.test_interop import MavProxy
    f = tmp_path / "porto.waypoints"
    write_qgc_wpl(f, porto_items())
    port = free_udp_port()
    mp = MavProxy(f"udpin:127.0.0.1:{port}", tmp_path / "home")
    run = None
    try:
        run = subprocess.Popen([sys.executable, "-m", "hil.run", str(f),
                                "--out", str(tmp_path / "run"), "--timeout", "400", "--gcs",
                                f"udpout:127.0.0.1:{port}"], stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True, start_new_session=True)
        mp.expect(r"Detected vehicle 1:1", 120.0)
        mp.out.seen_or_expect(r"Mode AUTO", 120.0, "the mode the built-in station set")
        mp.send("wp list")
        m = mp.expect(r"Requesting (\d+) waypoints", 20.0, "the mission download")
        assert int(m.group(1)) == 4                          # the file's 4 items (home stripped)
        mp.send("param fetch WPNAV_SPEED")
        mp.expect(r"WPNAV_SPEED = 1\.0", 20.0, "a parameter read over the second link")
        out, _ = run.communicate(timeout=300)
        assert run.returncode == 0, out[-3000:]
        assert "mission completed" in out
        assert mp.proc.poll() is None, "MAVProxy exited:\n" + mp.out.tail()
        check_porto_run(tmp_path / "run")
    finally:
        if run is not None and run.poll() is None:
            import os
            import signal
            os.killpg(run.pid, signal.SIGTERM)
            run.wait(timeout=30)
        mp.close()
