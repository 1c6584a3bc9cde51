from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from auv.vehicle.model import VehicleModel, load_vehicle

ROOT = Path(__file__).resolve().parents[1]
MARES = ROOT / "configs" / "vehicles" / "mares.yaml"

# How the two test workers share the suite (`pytest -n 2 --dist loadgroup`, the README's
# command). xdist hands out work units in the order given here, each worker holding the unit it
# runs and the next one; so the units go longest first and the run ends on short ones. A unit
# is a whole file, except in the files of SPLIT: there, tests that share a module-scoped
# fixture (one run of a stack, a study) stay one unit, and every other test is a unit of its
# own, so a long file's runs go to both workers and no shared run is made twice.
# Seconds measured per test (setup + call, the shared fixture's setup on its first test) in a
# 2-worker run of this machine at load 4-5 (before issue 15's speed-ups); only the ranking
# matters. A test not listed counts DEFAULT_S.
DEFAULT_S = 0.5
SPLIT = ("test_auv_run.py", "test_observers.py", "test_robustness.py", "test_hil_parts.py",
         "test_ekf_consistency.py", "test_hil.py", "test_scenarios.py", "test_mission_guidance.py",
         "test_campaign.py")
MEASURED_S = {
    "test_auv_run.py::test_harbour_box_launches_afloat_and_ends_afloat": 282.0,
    "test_auv_run.py::test_auv_run_flies_a_plan_file": 95.0,
    "test_custom_controller.py::test_auv_run_flies_the_mission_with_the_plugin_law": 60.0,
    "test_custom_controller.py::test_auv_sim_flies_the_plugin_law_in_process": 20.0,
    "test_mcap_kill.py::test_a_process_killed_mid_run_leaves_mcap_files_that_report": 26.0,
    "test_foxglove_live.py::test_a_websocket_client_sees_the_vehicle_move_in_simulation_time": 14.0,
    "test_foxglove_live.py::test_modes_arming_and_failsafes_reach_the_log_panel_topic": 5.0,
    "test_mcap.py::test_the_file_reads_back_with_the_mcap_reader": 15.0,
    "test_mcap.py::test_auv_report_gives_the_runs_own_metrics_exactly": 6.0,
    "test_ekf_consistency.py::test_ekf_attitude_and_position_nees_within_chi2_bounds": 169.0,
    "test_ekf_consistency.py::test_white_noise_bias_model_fails_the_same_bound": 29.0,
    "test_ekf_consistency.py::test_ekf_fix_nis_within_chi2_bounds": 0.1,
    "test_observers.py::test_fused_beats_pch_with_a_slow_lossy_beacon": 159.0,
    "test_observers.py::test_lyapunov_output_feedback_close_to_state_feedback_for_250_s": 102.0,
    "test_observers.py::test_observer_is_told_the_lagged_thruster_force": 28.0,
    "test_observers.py::test_lyapunov_observer_error_decays_at_the_designed_rate": 28.0,
    "test_observers.py::test_pch_observer_in_the_loop_800s_claim_shortened": 26.0,
    "test_observers.py::test_fused_body_frame_drift_model_follows_a_turning_drift": 24.0,
    "test_hil_parts.py::test_the_readme_results_are_unchanged_by_the_autopilot_object[ch6": 164.0,
    "test_hil_parts.py::test_the_readme_results_are_unchanged_by_the_autopilot_object[ch5": 62.0,
    "test_robustness.py::test_bounded_form_survives_the_issue_runs_in_output_feedback": 152.0,
    "test_robustness.py::test_thesis_law_capsizes_on_the_strong_current_spiral": 113.0,
    "test_hil.py::test_memory_stays_flat_over_5_minutes_of_lockstep": 61.0,
    "test_hil.py::test_random_frames_on_every_can_id_are_counted_and_the_run_completes": 52.0,
    "test_hil.py::test_lockstep_over_can_differs_only_by_the_dbc_quantisation": 33.0,
    "test_hil.py::test_garbage_on_every_zenoh_key_is_counted_and_changes_nothing_in_lockstep": 26.0,
    "test_hil.py::test_launcher_stops_every_child_on_ctrl_c": 25.0,
    "test_hil.py::test_launcher_leaves_no_child_after_success_and_after_a_child_failure": 21.0,
    "test_hil.py::test_lockstep_with_the_bounded_law_is_bit_identical_to_the_batch_run": 20.0,
    "test_hil.py::test_lockstep_over_zenoh_is_bit_identical_to_the_batch_run": 18.0,
    "test_hil.py::test_killing_the_autopilot_makes_the_plant_zero_thrust_within_its_timeout": 17.0,
    "test_hil.py::test_killing_the_plant_makes_the_autopilot_report_sensor_loss_and_go_safe": 13.0,
    "test_mission_guidance.py::test_a_square_mission_is_flown_in_order_with_a_loiter_then": 49.0,
    "test_mission_guidance.py::test_station_keeping_needs_the_frozen_heading": 29.0,
    "test_scenarios.py::test_pch_beats_backstepping_under_thesis_conditions": 49.0,
    "test_scenarios.py::test_underactuated_spiral_tracks_in_depth": 29.0,
    "test_scenarios.py::test_stage3_literal_estimates_drift_tracking_form_bounded": 29.0,
    "test_scenarios.py::test_underactuated_circle_converges_with_small_roll_and_thesis": 27.0,
    "test_scenarios.py::test_stage2_l2_term_reduces_the_disturbance_error_a_little": 19.0,
    "test_scenarios.py::test_stage1_added_mass_errors_stay_bounded_and_track": 10.0,
    "test_scenarios.py::test_stage1_nominal_literal_lags_tracking_form_does_not": 19.0,
    "test_plots.py::test_estimation_plot_is_written_for_an_observer_scenario": 46.0,
    "test_battery_mission.py::test_low_warns_and_the_mission_goes_on_then_critical_surfaces": 38.0,
    "test_campaign.py::test_a_worker_that_dies_mid_run_gives_a_failure_row_and_the_rest": 37.0,
    "test_campaign.py::test_shipped_campaigns_load_and_expand_to_at_least_100_valid_runs": 16.0,
    "test_campaign.py::test_tiny_campaign_on_local_cluster_rows_failures_and_resume": 21.0,
    "test_campaign.py::test_local_cluster_is_loopback_and_warms_each_worker_once": 18.0,
    "test_campaign.py::test_scheduler_option_runs_on_an_existing_cluster_and_leaves_it": 17.0,
    "test_controllers.py::test_backstepping_tracks_in_ideal_conditions": 25.0,
    "test_ground_plots.py::test_linger_keeps_recording_after_the_disarm_against_the_real": 27.0,
    "test_interop.py::test_mavproxy_drives_the_autopilot_process_from_its_stdin": 35.0,
    "test_interop.py::test_mavsdk_flies_a_mission_on_the_autopilot_process": 25.0,
    "test_autopilot_mavlink.py::test_the_autopilot_process_flies_a_mission_uploaded_over": 33.0,
    "test_autopilot_process_mavlink.py::test_heartbeat_identity": 30.0,
    "test_autopilot_process_mavlink.py::test_signing_unsigned_arm_refused_signed_accepted": 17.0,
    "test_battery.py::test_lockstep_with_the_monitor_and_a_drain_is_bit_identical_to_the_batch": 19.0,
    "test_qgc_connect.py::test_every_step_of_the_connect_sequence": 20.0,
    "test_mavlink_links.py::test_second_station_on_a_udpout_link": 28.0,
    "test_signing.py::test_forged_far_future_packet_cannot_lock_the_station_out": 20.0,
    "test_events.py::test_process_applies_mission_events_and_equals_in_process_run": 14.0,
}


def measured_s(item) -> float:
    key = f"{Path(str(item.fspath)).name}::{item.name}"
    return next((s for k, s in MEASURED_S.items() if key.startswith(k)), DEFAULT_S)


def shared_fixtures(item) -> set[str]:
    """The module-, class- and package-scoped fixtures the test uses (each one's run is shared)."""
    info = getattr(item, "_fixtureinfo", None)
    defs = getattr(info, "name2fixturedefs", {}) or {}
    return {name for name, d in defs.items() if d and d[-1].scope in ("module", "class", "package")}


def work_units(items) -> dict[int, str]:
    """id(item) -> its unit's name: the file, or in SPLIT files a fixture-sharing component."""
    unit: dict[int, str] = {}
    by_file: dict[str, list] = {}
    for it in items:
        by_file.setdefault(Path(str(it.fspath)).name, []).append(it)
    for name, its in by_file.items():
        if name not in SPLIT:
            unit.update((id(it), name) for it in its)
            continue
        parent = list(range(len(its)))                       # union-find over shared fixtures

        def root(i: int) -> int:
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = parent[i]
            return i
        first: dict[str, int] = {}
        for i, it in enumerate(its):
            for f in shared_fixtures(it):
                parent[root(i)] = root(first.setdefault(f, i))
        roots = sorted({root(i) for i in range(len(its))})
        # no "@" or "]" in a name: xdist reads "nodeid@name" back from the right
        unit.update((id(it), f"{name}:{roots.index(root(i))}") for i, it in enumerate(its))
    return unit


def pytest_configure(config) -> None:
    # xdist would otherwise reorder the units by their number of tests (its default), which
    # puts the long files with few tests last
    if hasattr(config.option, "loadscopereorder"):
        config.option.loadscopereorder = False
    if not hasattr(config, "workerinput"):          # once, in the controller (or a plain run)
        warm_kernels()


def warm_kernels() -> None:
    """Compile the kernels of a closed-loop run (the plant's, the observers', the bounded
    law's: auv/batch/warm.py) into numba's cache before any test (about 30 s on a fresh clone,
    1-2 s when they are there already): otherwise on a cold cache every process of the first
    tests would interpret them while its own child compiles them (auv/jit.py), and
    tests/test_plant_jit.py tests that path on a cache of its own."""
    import os
    import subprocess
    import sys
    subprocess.run([sys.executable, "-m", "auv.batch.warm"], env={**os.environ, "AUV_JIT": "wait"},
                   check=True, timeout=600, cwd=str(ROOT))


def pytest_collection_modifyitems(items) -> None:
    """Every test is marked with its work unit (xdist_group); units longest first, the tests of
    a unit in file order (stable sort)."""
    unit = work_units(items)
    cost: dict[str, float] = {}
    for it in items:
        cost[unit[id(it)]] = cost.get(unit[id(it)], 0.0) + measured_s(it)
        it.add_marker(pytest.mark.xdist_group(unit[id(it)]))
    items.sort(key=lambda it: (-cost[unit[id(it)]], unit[id(it)]))


@pytest.fixture(scope="session")
def mares_params():
    return load_vehicle(MARES)


@pytest.fixture(scope="session")
def mares(mares_params):
    return VehicleModel(mares_params)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
