"""Campaigns (batch/campaign, ``auv campaign``): validation of campaign files, expansion, and a
tiny campaign on a LocalCluster of 2 workers (table, resume, failure rows)."""
from __future__ import annotations

import csv
import json
import math
import signal
import textwrap
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import yaml

from auv.batch.campaign import expand, load_campaign
from auv.batch.campaign.engine import RunTable, dask_client, run_dask
from auv.vehicle.config import ConfigError

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "configs" / "scenarios"
CAMPAIGNS = sorted((ROOT / "configs" / "campaigns").glob("*.yaml"))


@contextmanager
def time_limit(seconds: int):
    """Fail (instead of hanging) when a cluster test takes longer than ``seconds``."""
    def boom(*_):
        raise TimeoutError(f"campaign test took longer than {seconds} s")
    old = signal.signal(signal.SIGALRM, boom)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def write(tmp_path: Path, text: str, name: str = "c.yaml") -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


TINY = f"""
name: tiny
overrides:                         # 12 s runs: ramps of 3 s, metrics over 4-10 s
  duration: 12.0
  t_settle: 4.0
  t_metrics_end: 10.0
  reference: {{t_ramp: 3.0}}
seeds: [1]
groups:
  - name: pch
    scenario: {SCEN / "ch5_spiral.yaml"}
  - name: pch_unstable             # ideal actuator and absurd gains: the plant really diverges
    scenario: {SCEN / "ch5_spiral.yaml"}
    overrides:
      plant: {{actuator: ideal}}
      controller: {{q_pos: 1.0e9, q_ang: 1.0e9}}
axes:
  - name: current_scale
    scale: [current.gauss_markov.B, current.gauss_markov.b_max]
    values: [0.5, 1.5]
  - name: added_mass_scale         # -1 is invalid: those runs become config-error rows
    set: true_vehicle.added_mass_scale
    values: [1.0, -1.0]
"""


def read_rows(path: Path) -> tuple[list[str], list[dict]]:
    with path.open(newline="") as f:
        r = csv.DictReader(f)
        return list(r.fieldnames or []), list(r)


# ------------------------------------------------------------------------- the tiny campaign
def ok_med(rows, scale):
    """The median RMS, as the envelope table prints it, of the good pch runs at one scale."""
    x = sorted(float(r["rms_pos_error_m"]) for r in rows
               if r["group"] == "pch" and not r["failure"] and float(r["current_scale"]) == scale)
    return f"{float(np.median(x)):.3g}"


def test_tiny_campaign_on_local_cluster_rows_failures_and_resume(tmp_path, capsys):
    from auv.batch.campaign.cli import main
    camp = write(tmp_path, TINY)
    out = tmp_path / "out"
    c = load_campaign(camp)
    with time_limit(240):
        assert main([str(camp), "--out", str(out), "--workers", "2", "--no-plots"]) == 0
    first = capsys.readouterr().out
    assert "LocalCluster: 2 worker processes" in first and "http://127.0.0.1:" in first
    header, rows = read_rows(out / "runs.csv")
    assert header == c.columns()
    assert len(rows) == c.n_runs == 8
    assert len({r["run_id"] for r in rows}) == 8
    assert {r["group"] for r in rows} == {"pch", "pch_unstable"}
    assert sorted((r["group"], float(r["current_scale"]), float(r["added_mass_scale"])) for r in rows) == \
        sorted((g, k, a) for g in ("pch", "pch_unstable") for k in (0.5, 1.5) for a in (1.0, -1.0))
    assert all(r["seed"] == "1" for r in rows)
    for r in rows:
        if float(r["added_mass_scale"]) < 0:        # invalid config: a row naming the error
            assert r["failure"].startswith("config error:"), r
            assert "added_mass_scale" in r["failure"] and "must be > 0" in r["failure"]
            assert r["rms_pos_error_m"] == ""
        elif r["group"] == "pch_unstable":          # real divergence of the plant
            assert r["failure"].startswith("diverged at"), r
            assert float(r["diverged_at_s"]) < 1.0
        else:                                      # the runs that worked: finite, plausible
            assert r["failure"] == "", r
            rms = float(r["rms_pos_error_m"])
            assert 0.0 < rms < 30.0                 # starts ~10 m off the helix, 12 s run
            assert float(r["max_pos_error_m"]) >= rms
            assert 0.0 <= float(r["max_abs_roll_rad"]) < math.pi / 2
            assert float(r["max_abs_roll_rad"]) >= float(r["max_abs_roll_rad_after_settle"])
            assert 0.0 <= float(r["saturated_fraction_after_settle"]) <= 1.0
            assert float(r["sim_time_s"]) == pytest.approx(12.0, abs=0.01)
            assert r["est_rms_horiz_error_m"] == ""  # no observer in this scenario
        assert float(r["wall_time_s"]) > 0 and r["worker"]
    # the two current strengths are different runs: the 1.5x current gives other errors
    ok = {float(r["current_scale"]): float(r["rms_pos_error_m"]) for r in rows
          if r["group"] == "pch" and not r["failure"]}
    assert set(ok) == {0.5, 1.5} and ok[0.5] != ok[1.5]
    s = json.loads((out / "summary.json").read_text())
    assert s["n_done"] == 8
    assert s["groups"]["pch"]["all"]["n_failed"] == 2
    assert s["groups"]["pch_unstable"]["all"]["failure_rate"] == 1.0
    assert s["groups"]["pch"]["by_axis"]["added_mass_scale"]["1.0"]["failure_rate"] == 0.0
    assert s["groups"]["pch_unstable"]["all"]["failures"] == {"config error": 2, "diverged": 2}
    assert "| pch |" in (out / "summary.md").read_text()
    env = (out / "envelope.md").read_text().splitlines()   # a row per group, a cell per value
    pch_row = next(line for line in env if line.startswith("| pch |"))
    assert pch_row.count("(") == 2 and f"{ok_med(rows, 0.5)} (1/" in pch_row

    # resume: the second invocation runs nothing (no cluster needed) and leaves the table as it was
    before = (out / "runs.csv").read_bytes()
    with time_limit(60):
        assert main([str(camp), "--out", str(out), "--workers", "2"]) == 0
    second = capsys.readouterr().out
    assert "8 already in" in second and "0 to run" in second and "LocalCluster" not in second
    assert (out / "runs.csv").read_bytes() == before
    assert (out / "envelope.png").stat().st_size > 0 and (out / "failure_map.png").stat().st_size > 0


def test_run_table_reads_back_what_it_wrote_and_survives_a_layout_change(tmp_path):
    cols = ["run_id", "group", "k", "seed", "failure", "rms_pos_error_m", "worker"]
    t = RunTable(tmp_path / "runs.csv", cols)
    rows = [{"run_id": "0123e4567890", "group": "007", "k": 1.5, "seed": 3, "failure": "",
             "rms_pos_error_m": 0.1 + 0.2, "worker": "h:1"},
            {"run_id": "000000000001", "group": "a,b", "k": "strong", "seed": None,
             "failure": 'config error: x.yaml: a: "bad", really', "rms_pos_error_m": None, "worker": "h:2"}]
    for r in rows:
        t.append(r)
    back = RunTable(tmp_path / "runs.csv", cols).rows
    assert list(back) == ["0123e4567890", "000000000001"]
    assert back["0123e4567890"] == rows[0]              # exact float round trip, ids stay text
    assert back["000000000001"]["failure"] == rows[1]["failure"]
    assert back["000000000001"]["group"] == "a,b" and back["000000000001"]["rms_pos_error_m"] is None
    wider = cols[:3] + ["j"] + cols[3:]                  # an axis added: rewritten, rows kept
    t2 = RunTable(tmp_path / "runs.csv", wider)
    assert set(t2.rows) == set(back)
    assert read_rows(tmp_path / "runs.csv")[0] == wider


# ------------------------------------------------------------------------ file validation
def test_campaign_file_errors_are_one_line_with_hints(tmp_path):
    base = yaml.safe_load(TINY)

    def bad(mut, *expect):
        d = json.loads(json.dumps(base))
        mut(d)
        p = tmp_path / "bad.yaml"
        p.write_text(yaml.safe_dump(d))
        with pytest.raises(ConfigError) as ei:
            load_campaign(p)
        msg = str(ei.value)
        assert "\n" not in msg and msg.startswith("bad.yaml: ")
        for e in expect:
            assert e in msg, msg

    bad(lambda d: d.update(grups=d.pop("groups")), "grups", "did you mean 'groups'")
    bad(lambda d: d["axes"][0].update(value=d["axes"][0].pop("values")), "axes[0].value",
        "did you mean 'values'")
    bad(lambda d: d["axes"][1].update(set="true_vehicel.added_mass_scale"), "true_vehicel",
        "did you mean 'true_vehicle'")
    bad(lambda d: d["axes"][1].update(scale="true_vehicle.added_mass_scale"),      # both set and scale
        "exactly one of 'set'")
    bad(lambda d: d["axes"][0].update(scale=["current.gauss_markov.C"]),            # not in the base file
        "current.gauss_markov.C", "not in ch5_spiral.yaml")
    bad(lambda d: d["axes"][0].update(scale=["reference.type"]),                    # not a number
        "reference.type", "not a number")
    bad(lambda d: d["axes"][0].update(values=[1.0, "strong"]), "values[1]", "finite numbers")
    bad(lambda d: d["axes"][0].update(values=[]), "values", "non-empty list")
    bad(lambda d: d["axes"][1].update(name="current_scale"), "repeated axis name")
    bad(lambda d: d["axes"][1].update(name="failure"), "column of the run table")
    bad(lambda d: d["groups"][0].update(scenario="nope.yaml"), "file not found")
    bad(lambda d: d["groups"][1].update(name="pch"), "repeated group name")
    bad(lambda d: d["groups"][0].update(overrides={"controler": {}}), "did you mean 'controller'")
    bad(lambda d: d.update(seeds=[1, 1]), "repeated seed")
    bad(lambda d: d.update(plots={"envelope": "current"}), "no axis named 'current'",
        "did you mean 'current_scale'")


def test_scale_axis_multiplies_the_base_file_values_and_ids_are_stable(tmp_path):
    camp = write(tmp_path, TINY)
    specs = expand(load_campaign(camp))
    gm = yaml.safe_load((SCEN / "ch5_spiral.yaml").read_text())["current"]["gauss_markov"]
    for s in specs:
        k = s.params["current_scale"]
        got = s.overrides["current"]["gauss_markov"]
        assert got["B"] == pytest.approx([k * x for x in gm["B"]])
        assert got["b_max"] == pytest.approx([k * x for x in gm["b_max"]])
        assert set(got) == {"B", "b_max"}                 # only the swept paths are overridden
        assert s.overrides["true_vehicle"]["added_mass_scale"] == s.params["added_mass_scale"]
        assert s.overrides["seed"] == 1
    again = expand(load_campaign(camp))
    assert [s.run_id for s in again] == [s.run_id for s in specs]
    assert len({s.run_id for s in specs}) == len(specs)
    # the first runs cover every group (what --limit runs)
    assert {s.group for s in specs[:2]} == {"pch", "pch_unstable"}


@pytest.mark.parametrize("path", CAMPAIGNS, ids=[p.stem for p in CAMPAIGNS])
def test_shipped_campaigns_load_and_expand_to_at_least_100_valid_runs(path):
    from auv.scenario import load_scenario
    c = load_campaign(path)
    specs = expand(c)
    assert len(specs) == c.n_runs >= 100
    assert len({s.run_id for s in specs}) == len(specs)
    for s in specs:                                 # every run's scenario is valid as expanded
        sc = load_scenario(s.scenario, s.overrides)
        assert sc.seed == s.seed
    assert len(CAMPAIGNS) >= 2


# ------------------------------------------------------------- existing cluster, dead worker
def test_scheduler_option_runs_on_an_existing_cluster_and_leaves_it_running(tmp_path, capsys):
    from distributed import Client, LocalCluster

    from auv.batch.campaign.cli import main
    camp = write(tmp_path, TINY)
    with time_limit(180), LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                       host="127.0.0.1", dashboard_address="127.0.0.1:0") as cluster:
        assert main([str(camp), "--scheduler", cluster.scheduler_address, "--out", str(tmp_path / "o"),
                     "--limit", "2", "--no-plots"]) == 0
        assert f"scheduler {cluster.scheduler_address}: 1 workers" in capsys.readouterr().out
        with Client(cluster) as c2:                   # still up, same worker, nothing left on it
            pid = c2.run(lambda: __import__("os").getpid())
            assert len(pid) == 1
            assert c2.processing() == {w: [] for w in pid} or not any(c2.processing().values())
    _, rows = read_rows(tmp_path / "o" / "runs.csv")
    assert len(rows) == 2 and {r["group"] for r in rows} == {"pch", "pch_unstable"}
    assert all(r["worker"].endswith(f":{next(iter(pid.values()))}") for r in rows)


def test_a_local_cluster_is_loopback_warms_resumes_and_survives_a_worker_that_dies(tmp_path):
    """One LocalCluster of 2 workers (starting one costs about 8 CPU s), in two parts.
    1. Its scheduler, workers and dashboard listen on 127.0.0.1; each worker ran the numba
       warm-up plugin; runs submitted through ``run_dask`` come back as rows; an interrupted
       table keeps its rows and the rest runs on the next call.
    2. A worker process killed under a run (allowed-failures 0: the scheduler gives up on the
       task at once) -> that run's row says KilledWorker; the other runs still come back (a
       short run the scheduler had already queued on the same worker dies with it: KilledWorker
       too)."""
    import os
    import threading

    import dask
    import psutil
    camp = write(tmp_path, TINY)
    c = load_campaign(camp)
    specs = [s for s in expand(c) if s.group == "pch" and s.params["added_mass_scale"] == 1.0]
    table = RunTable(tmp_path / "runs.csv", c.columns())
    long_run = type(specs[0])(**{**specs[0].__dict__, "run_id": "long00000000",
                                 "overrides": {**specs[0].overrides, "duration": 400.0,
                                               "t_metrics_end": 340.0, "reference": {"t_ramp": 60.0}}})
    rows: list[dict] = []
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}), time_limit(240), \
            dask_client(workers=2) as client:
        # 1. loopback, warm-up, resume
        info = client.scheduler_info()
        assert client.scheduler.address.startswith("tcp://127.0.0.1:")
        assert len(info["workers"]) == 2
        assert all(w.startswith("tcp://127.0.0.1:") for w in info["workers"])
        assert client.dashboard_link.startswith("http://127.0.0.1:")
        assert all(v["nanny"].startswith("tcp://127.0.0.1:") for v in info["workers"].values())
        pids = client.run(os.getpid)                 # worker address -> its process id
        listening = [n.laddr for p in [os.getpid(), *pids.values()]      # scheduler + workers
                     for n in psutil.Process(p).net_connections("tcp") if n.status == psutil.CONN_LISTEN]
        assert len(listening) >= 5 and all(a.ip == "127.0.0.1" for a in listening), listening
        warm = client.run(lambda dask_worker: getattr(dask_worker, "auv_warm_s", None))
        assert len(warm) == 2 and all(v is not None and v > 0 for v in warm.values())
        run_dask(client, specs[:1], table.append)           # "interrupted" after one run
        assert len(RunTable(tmp_path / "runs.csv", c.columns()).rows) == 1
        todo = [s for s in specs if s.run_id not in table.rows]
        assert len(todo) == 1
        run_dask(client, todo, table.append)
        back = RunTable(tmp_path / "runs.csv", c.columns()).rows
        assert set(back) == {s.run_id for s in specs}
        assert all(not r["failure"] and r["rms_pos_error_m"] > 0 for r in back.values())

        # 2. a worker killed under the long run
        def kill_when_running() -> None:
            for _ in range(600):
                for w, keys in client.processing().items():
                    if any("long00000000" in str(k) for k in keys):
                        os.kill(pids[w], signal.SIGKILL)
                        return
                threading.Event().wait(0.05)
        killer = threading.Thread(target=kill_when_running, daemon=True)
        killer.start()
        run_dask(client, [long_run, *specs], rows.append)
        killer.join(5)
    by_id = {r["run_id"]: r for r in rows}
    assert set(by_id) == {"long00000000", *(s.run_id for s in specs)}
    assert by_id["long00000000"]["failure"].startswith("worker failed: KilledWorker"), by_id["long00000000"]
    short = [by_id[s.run_id] for s in specs]
    assert all(r["failure"].startswith("worker failed: KilledWorker") for r in short if r["failure"])
    assert any(not r["failure"] and r["rms_pos_error_m"] > 0 for r in short), [r["failure"] for r in rows]


def test_auv_campaign_subcommand_config_error_exit_2_and_dry_run_writes_nothing(tmp_path, capsys):
    from auv.cli import main as auv
    bad = write(tmp_path, TINY.replace("seeds: [1]", "seed: [1]"), "bad.yaml")
    assert auv(["campaign", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().out
    assert "config error: bad.yaml: seed: unknown key (did you mean 'seeds'?)" in " ".join(err.split())
    good = write(tmp_path, TINY)
    assert auv(["campaign", str(good), "--out", str(tmp_path / "o"), "--dry-run"]) == 0
    assert "= 8 runs; 0 already in" in " ".join(capsys.readouterr().out.split())
    assert not (tmp_path / "o").exists()


def test_a_group_whose_own_scenario_does_not_load_is_one_error_before_any_run(tmp_path, capsys):
    """A typo in a group's fixed overrides is reported once, as a one-line config error with
    exit code 2, not as a failure row for every run of the group."""
    from auv.batch.campaign.cli import main
    camp = write(tmp_path, f"""
        name: typo
        groups:
          - name: a
            scenario: {SCEN / "ch5_spiral.yaml"}
            overrides: {{controller: {{form: bonded}}}}
        """)
    assert main([str(camp), "--out", str(tmp_path / "out"), "--serial"]) == 2
    err = capsys.readouterr().out.strip()
    assert len(err.splitlines()) == 1
    assert "groups[0] (a).overrides" in err and "controller.form" in err and "'bounded'" in err
    assert not (tmp_path / "out" / "runs.csv").exists()
