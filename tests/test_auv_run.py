"""The whole stack in one command (`auv run`): plant, autopilot (MAVLink) and ground station as
three processes; a YAML mission with a beacon outage and a depth dropout burst is uploaded,
armed, flown to the end; metrics, plots and the tlog are written.

Two runs serve every test here (module fixtures): the main job (harbour_box.yaml, whose events
are a beacon outage, a GCS link loss and a depth dropout burst) and a QGroundControl .plan
with MAVProxy joining as a second station. The .waypoints format resolves and uploads as the
.plan does (tests/test_run_resolve.py, tests/test_ground.py), so it needs no run of its own."""
from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys

import numpy as np
import psutil
import pytest
from pymavlink import mavutil

from auv.hil.run import main as auv_run
from tests.conftest import ROOT
from auv.vehicle import mission as mi
from auv.vehicle.geo import ned_to_geodetic
from auv.vehicle.mission import MissionItem, Origin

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


def afloat_after_disarm(out, linger: float = 60.0) -> tuple[float, float, float]:
    """(disarm time, deepest and shallowest true depth from the disarm to the end of the run) from
    the plant's history and the ground station's summary (vehicle time)."""
    summ = json.loads((out / "ground" / "summary.json").read_text())
    h = np.load(out / "history.npz")
    t, z = h["t"], h["position"][:, 2]
    t_disarm = summ["disarmed_at_s"] + summ["mission_start_vehicle_s"]   # mission -> vehicle time
    after = t >= t_disarm
    assert t[-1] - t_disarm >= linger - 1.0                          # the run went on for --linger
    return t_disarm, float(z[after].max()), float(z[after].min())


# ------------------------------------------------------------------ the main job: harbour_box

@pytest.fixture(scope="module")
def harbour(tmp_path_factory):
    """`auv run configs/missions/harbour_box.yaml`, once for the module: (out, rc, the child
    processes still running after it returned)."""
    out = tmp_path_factory.mktemp("harbour_box")
    me = psutil.Process()
    before = {p.pid for p in me.children(recursive=True)}
    rc = auv_run([str(ROOT / "configs" / "missions" / "harbour_box.yaml"), "--out", str(out),
                  "--timeout", "900"])
    left = {p.pid for p in me.children(recursive=True)} - before
    return out, rc, left


def test_harbour_box_launches_afloat_and_ends_afloat(harbour):
    """The main job: launched afloat at home, flown with the bounded law, it rises over the
    launch point after RTL and floats for 60 s after the disarm; it never leaves the water by
    more than 0.5 m."""
    out, rc, _ = harbour
    assert rc == 0, (out / "ground.log").read_text()[-2000:]
    m = json.loads((out / "metrics.json").read_text())
    summ = json.loads((out / "ground" / "summary.json").read_text())
    # the last item (RTL) is reached; others may fall in the ground station's link loss
    assert 7 in summ["items_reached"] and set(summ["items_reached"]) <= set(range(1, 8))
    h = np.load(out / "history.npz")
    assert h["position"][0, 2] < 0.2                                # launched afloat
    _, deepest, shallowest = afloat_after_disarm(out)
    assert deepest <= 0.5 and shallowest > -0.5
    assert m["min_depth_m"] > -0.5                                  # never out of the water
    assert m["max_abs_roll_rad_after_settle"] < 0.5
    assert m["rms_pos_error_m"] < 3.0
    # real time until the mission starts (measured 3.0 s of vehicle time), then full speed
    ast = json.loads((out / "autopilot_stats.json").read_text())
    assert ast["prelaunch_realtime"] and ast["first_drive_t"] < 15.0
    assert m["sim_time_s"] > 20 * ast["prelaunch_wall_s"]


# The harbour_box run is also the YAML-mission run with a beacon outage and a depth dropout
# burst (it has both, 120 s and 60 s long, where short_box.yaml, the former run, had 60 s and
# 30 s): one run shows the plant applies them, the estimate holds through them, and the tlog,
# plots and process clean-up of `auv run`. Every item reached in order: the .plan run below.
def test_auv_run_flies_a_yaml_mission_with_a_beacon_outage_to_the_end(harbour):
    out, rc, left = harbour
    assert rc == 0, (out / "ground.log").read_text()[-2000:]
    m = json.loads((out / "metrics.json").read_text())
    events = [e["kind"] for e in m["hil"]["plant"]["events"]]
    assert events == ["beacon_outage", "beacon_outage", "sensor_dropout", "sensor_dropout"]
    assert m["rms_pos_error_m"] < 4.0                                # bounded tracking error
    assert m["est_rms_horiz_error_m"] < 1.5                          # through the outage
    assert m["max_abs_roll_rad_after_settle"] < 1.0                  # no capsize
    assert m["min_depth_m"] > -0.5 and m["final_depth_m"] <= 0.5    # afloat, never out of the water
    log = mavutil.mavlink_connection(str(out / "ground" / "ground.tlog"))
    kinds = set()
    while (msg := log.recv_match()) is not None:
        kinds.add(msg.get_type())
    assert {"HEARTBEAT", "ATTITUDE", "MISSION_ITEM_REACHED"} <= kinds
    # the ground station's MCAP: what it saw, on the vehicle's clock, beside the processes' logs
    from auv.record.reader import read_run
    g = read_run(out / "ground" / "ground.mcap")
    seen = g.json["/mavlink/ground"]
    assert g.complete and {m["name"] for m in seen} >= {"HEARTBEAT", "ATTITUDE",
                                                        "MISSION_ITEM_REACHED", "COMMAND_LONG"}
    t_disarm, _, _ = afloat_after_disarm(out)
    assert seen[-1]["t"] >= t_disarm + 55.0                         # to the end of the linger
    for png in ("closed_loop.png", "ground/track.png", "ground/depth.png"):
        assert (out / png).stat().st_size > 10_000
    assert not left                                                  # nothing left running


# ------------------------------------------------- a ground station's file, a second station

def check_porto_run(out, linger: float = 60.0) -> None:
    summ = json.loads((out / "ground" / "summary.json").read_text())
    assert summ["items_reached"] == [0, 1, 2, 3]                    # home stripped: 4 items
    assert summ["origin"][:2] == [PORTO.lat, PORTO.lon]
    m = json.loads((out / "metrics.json").read_text())
    assert m["min_depth_m"] > -0.5
    _, deepest, _ = afloat_after_disarm(out, linger)
    assert deepest <= 0.5


PORTO_LINGER = 20.0      # s; the 60 s float after the disarm is the harbour_box run's check


@pytest.fixture(scope="module")
def porto(tmp_path_factory):
    """``auv run porto.plan --linger 20 --spin-us 100 --gcs udpout:127.0.0.1:P``, once for the module, with
    MAVProxy listening on P (as it would for ArduPilot SITL's --out) when it is installed:
    it is asked for the vehicle, its mode, the mission the built-in station uploads, and a
    parameter, while the file is flown to the end. Returns what the tests check."""
    from auv.scenario.missions import write_plan
    from tests.interop_helpers import free_udp_port
    tmp = tmp_path_factory.mktemp("porto")
    f = tmp / "porto.plan"
    write_plan(f, porto_items(), PORTO)
    mp, gcs, mp_error, mp_seen = None, [], None, {}
    if importlib.util.find_spec("MAVProxy") is not None:
        from tests.test_interop import MavProxy
        port = free_udp_port()
        mp = MavProxy(f"udpin:127.0.0.1:{port}", tmp / "home")
        gcs = ["--gcs", f"udpout:127.0.0.1:{port}"]
    run = None
    try:
        run = subprocess.Popen([sys.executable, "-m", "auv.hil.run", str(f), "--out", str(tmp / "run"),
                                "--timeout", "400", "--linger", f"{PORTO_LINGER:g}", "--spin-us", "100",
                                *gcs],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                               start_new_session=True)
        if mp is not None:
            try:
                mp.expect(r"Detected vehicle 1:1", 120.0)
                mp.out.seen_or_expect(r"Mode AUTO", 120.0, "the mode the built-in station set")
                mp.send("wp list")
                got = mp.expect(r"Requesting (\d+) waypoints", 20.0, "the mission download")
                mp_seen["n_items"] = int(got.group(1))
                mp.send("param fetch WPNAV_SPEED")
                mp.expect(r"WPNAV_SPEED = 1\.0", 20.0, "a parameter read over the second link")
                mp_seen["param"] = True
            except Exception as exc:          # the MAVProxy test reports it; the run goes on
                mp_error = f"{exc!r}\n{mp.out.tail()}"
        text, _ = run.communicate(timeout=300)
        if mp is not None:
            mp_seen["alive_at_end"] = mp.proc.poll() is None
            mp_seen["tail"] = mp.out.tail()
    finally:
        if run is not None and run.poll() is None:
            os.killpg(run.pid, signal.SIGTERM)
            run.wait(timeout=30)
        if mp is not None:
            mp.close()
    return {"out": tmp / "run", "rc": run.returncode, "text": text, "mavproxy": mp is not None,
            "mp_error": mp_error, "mp_seen": mp_seen}


def test_auv_run_flies_a_plan_file(porto):
    """A QGroundControl .plan (home near Porto, 2 waypoints at 5 and 8 m, a loiter, RTL) on the
    field scenario: flown to the end, every item reached in order, afloat after."""
    assert porto["rc"] == 0, porto["text"][-3000:]
    assert "mission completed" in porto["text"]
    check_porto_run(porto["out"], PORTO_LINGER)


def test_auv_run_passes_its_spin_to_both_processes(porto):
    """``--spin-us 100`` reaches the plant's and the autopilot's lockstep waits (100: not the
    default on any machine), and both polled."""
    assert porto["rc"] == 0, porto["text"][-3000:]
    for name in ("plant_stats.json", "autopilot_stats.json"):
        st = json.loads((porto["out"] / name).read_text())
        assert st["lockstep_spin_us"] == 100.0 and st["spins"] + st["spin_misses"] > 100, (name, st)


def test_mavproxy_joins_auv_run_of_a_plan_file_as_a_second_station(porto):
    """MAVProxy on ``--gcs udpout:127.0.0.1:P`` sees the vehicle, its mode (AUTO) and the
    mission the built-in station uploads, and reads a parameter, while the file is flown."""
    if not porto["mavproxy"]:
        pytest.skip("MAVProxy is not installed (pip install --no-deps MAVProxy pyserial)")
    assert porto["mp_error"] is None, porto["mp_error"]
    assert porto["mp_seen"]["n_items"] == 4                  # the file's 4 items (home stripped)
    assert porto["mp_seen"]["param"]
    assert porto["mp_seen"]["alive_at_end"], "MAVProxy exited:\n" + porto["mp_seen"]["tail"]
    assert porto["rc"] == 0, porto["text"][-3000:]
