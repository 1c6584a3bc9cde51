from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from auv.vehicle.model import VehicleModel, load_vehicle

ROOT = Path(__file__).resolve().parents[1]
MARES = ROOT / "configs" / "vehicles" / "mares.yaml"

# How the test workers share the suite (`pytest -n 3 --dist loadgroup`, the README's
# command). xdist hands out work units in the order given here, each worker holding the unit it
# runs and the next one; so the units go longest first and the run ends on short ones. A unit
# is a whole file, except in the files of SPLIT: there, tests that share a module-scoped
# fixture (one run of a stack, a study) stay one unit, and every other test is a unit of its
# own, so a long file's runs go to every worker and no shared run is made twice.
# Seconds measured per test (setup + call, the shared fixture's setup on its first test; a
# parametrized test: the mean of its cases) in a 3-worker run on this 2-core machine; only the
# ranking matters. A test not listed counts DEFAULT_S.
DEFAULT_S = 0.5
SPLIT = ("test_auv_run.py", "test_observers.py", "test_robustness.py", "test_hil_parts.py",
         "test_ekf_consistency.py", "test_hil.py", "test_scenarios.py", "test_mission_guidance.py",
         "test_campaign.py")
MEASURED_S = {
    "test_auv_run.py::test_harbour_box_launches_afloat_and_ends_afloat": 62.7,
    "test_auv_run.py::test_auv_run_flies_a_plan_file": 25.5,
    "test_plant_jit.py::test_kernels_on_a_cold_cache_compile_one_at_a_time": 20.7,
    "test_custom_controller.py::test_auv_run_flies_the_mission_with_the_plugin_law": 19.5,
    "test_observers.py::test_fused_beats_pch_with_a_slow_lossy_beacon": 19.1,
    "test_robustness.py::test_thesis_law_capsizes_on_the_strong_current_spiral": 18.1,
    "test_hil.py::test_memory_stays_flat_over_5_minutes_of_lockstep": 15.6,
    "test_robustness.py::test_bounded_form_survives_the_issue_runs_in_output_feedback": 15.5,
    "test_mavlink_links.py::test_second_station_on_a_udpout_link": 15.5,
    "test_hil_parts.py::test_the_readme_results_are_unchanged_by_the_autopilot_object": 13.7,
    "test_mcap_kill.py::test_a_process_killed_mid_run_leaves_mcap_files_that_report": 13.5,
    "test_campaign.py::test_a_local_cluster_is_loopback_warms_resumes_and_survives_a_worker_that_dies": 15.0,
    "test_qgc_connect.py::test_what_the_fly_view_reads_unasked": 13.1,
    "test_ekf_consistency.py::test_ekf_attitude_and_position_nees_within_chi2_bounds": 12.0,
    "test_hil.py::test_random_frames_on_every_can_id_are_counted_and_the_run_completes": 11.3,
    "test_signing.py::test_forged_far_future_packet_cannot_lock_the_station_out": 10.4,
    "test_mavlink_standard.py::test_home_position_is_streamed_and_sent_on_every_change": 10.3,
    "test_autopilot_process_mavlink.py::test_signing_unsigned_arm_refused_signed_accepted": 10.0,
    "test_interop.py::test_mavsdk_flies_a_mission_on_the_autopilot_process": 9.9,
    "test_battery_mission.py::test_low_warns_and_the_mission_goes_on_then_critical_surfaces": 9.9,
    "test_ground_plots.py::test_linger_keeps_recording_after_the_disarm_against_the_real_autopilot": 9.8,
    "test_autopilot_process_mavlink.py::test_stream_default_rates_and_set_message_interval": 9.6,
    "test_mavlink_links.py::test_a_link_to_nobody_does_not_stop_the_vehicle": 9.5,
    "test_hil.py::test_lockstep_over_can_differs_only_by_the_dbc_quantisation": 9.5,
    "test_campaign.py::test_tiny_campaign_on_local_cluster_rows_failures_and_resume": 9.4,
    "test_ground.py::test_cli_arm_refused_exits_1_with_reason": 9.1,
    "test_foxglove_live.py::test_a_websocket_client_sees_the_vehicle_move_in_simulation_time": 9.0,
    "test_observers.py::test_lyapunov_output_feedback_close_to_state_feedback_for_250_s": 8.7,
    "test_plant_jit.py::test_a_cold_start_steps_at_once_and_switches_to_the_compiled_kernel": 8.4,
    "test_hil.py::test_killing_the_autopilot_makes_the_plant_zero_thrust_within_its_timeout": 7.6,
    "test_signing.py::test_a_replayed_signed_arm_does_not_arm": 7.0,
    "test_hil.py::test_a_paced_lockstep_run_keeps_to_its_speedup_and_is_bit_identical_to_the_batch_run": 6.9,
    "test_interop.py::test_mavproxy_drives_the_autopilot_process_from_its_stdin": 6.9,
    "test_hil.py::test_launcher_stops_every_child_on_ctrl_c": 6.3,
    "test_ground_events.py::test_muted_station_sends_nothing_hears_nothing_and_vehicle_fails_safe": 6.1,
    "test_autopilot_process_mavlink.py::test_failsafe_gcs_link_loss_surfaces": 5.9,
    "test_signing.py::test_unsigned_command_on_the_second_link_is_refused": 5.9,
    "test_campaign.py::test_scheduler_option_runs_on_an_existing_cluster_and_leaves_it_running": 5.9,
    "test_autopilot_mavlink.py::test_the_autopilot_process_flies_a_mission_uploaded_over_mavlink": 5.8,
    "test_custom_controller.py::test_auv_sim_flies_the_plugin_law_in_process": 5.4,
    "test_cli.py::test_auv_sim_runs_a_scenario": 5.4,
    "test_hil.py::test_garbage_on_every_zenoh_key_is_counted_and_changes_nothing_in_lockstep": 5.3,
    "test_custom_controller.py::test_the_installed_package_registers_in_the_controller_group": 5.3,
    "test_mavlink_standard.py::test_available_modes_list_every_mode_with_its_standard_mode": 5.2,
    "test_autopilot_process_mavlink.py::test_interrupted_upload_and_invalid_items_keep_the_old_mission": 5.0,
    "test_mavlink_standard.py::test_gps_raw_int_and_the_gps_bit_follow_the_receiver": 5.0,
    "test_ekf_consistency.py::test_white_noise_bias_model_fails_the_same_bound": 4.9,
    "test_hil.py::test_lockstep_over_zenoh_is_bit_identical_to_the_batch_run": 4.9,
    "test_mavlink_vehicle.py::test_set_message_interval": 4.9,
    "test_battery.py::test_lockstep_with_the_monitor_and_a_drain_is_bit_identical_to_the_batch_run": 4.7,
    "test_mission_guidance.py::test_a_square_mission_is_flown_in_order_with_a_loiter_then_station_is_kept": 4.4,
    "test_events.py::test_process_applies_mission_events_and_equals_in_process_run": 4.4,
    "test_hil.py::test_lockstep_with_the_bounded_law_is_bit_identical_to_the_batch_run": 4.4,
    "test_autopilot_process_mavlink.py::test_heartbeat_identity": 4.4,
    "test_observers.py::test_pch_observer_in_the_loop_800s_claim_shortened": 4.4,
    "test_ground.py::test_upload_and_download_survive_dropped_messages": 4.3,
    "test_mavlink_standard.py::test_battery_failsafe_warns_low_and_surfaces_at_critical": 4.3,
    "test_ground_events.py::test_cli_applies_the_link_loss_window_and_records_it": 4.0,
    "test_mavlink_vehicle.py::test_streams_default_rates_and_values": 4.0,
    "test_mavlink_vehicle.py::test_heartbeat_identity": 4.0,
    "test_plant_jit.py::test_the_interpreted_kernel_gives_the_compiled_rows_bit_for_bit": 3.9,
    "test_ground.py::test_follow_reports_each_item_and_completion": 3.8,
    "test_mcap.py::test_auv_report_gives_the_runs_own_metrics_exactly": 3.7,
    "test_ground.py::test_cli_runs_mission_to_completion_tlog_plots_summary": 3.6,
    "test_mavlink_standard.py::test_set_standard_mode_and_current_mode_round_trip": 3.6,
    "test_mcap.py::test_a_killed_writer_loses_at_most_its_last_second": 3.5,
    "test_plots.py::test_estimation_plot_is_written_for_an_observer_scenario": 3.5,
    "test_hil.py::test_killing_the_plant_makes_the_autopilot_report_sensor_loss_and_go_safe": 3.4,
    "test_mavlink_vehicle.py::test_failsafe_beacon_outage_poshold_and_continue": 3.4,
    "test_hil.py::test_launcher_leaves_no_child_after_success_and_after_a_child_failure": 3.4,
    "test_observers.py::test_fused_body_frame_drift_model_follows_a_turning_drift": 3.4,
    "test_qgc_connect.py::test_every_step_of_the_connect_sequence": 3.3,
    "test_mavlink_standard.py::test_battery_status_and_sys_status_fields": 3.2,
    "test_interop.py::test_mavproxy_listening_with_udpin_hears_the_vehicle_through_its_peers": 3.1,
    "test_mcap.py::test_the_file_reads_back_with_the_mcap_reader": 3.1,
    "test_ground.py::test_cli_timeout_exits_1_naming_what_was_not_reached": 3.0,
    "test_autopilot_process_mavlink.py::test_prearm_refusal_then_arm_and_disarm": 3.0,
    "test_gnss.py::test_lockstep_at_the_surface_with_gnss_is_bit_identical_to_the_batch_run": 2.9,
    "test_scenarios.py::test_pch_beats_backstepping_under_thesis_conditions": 2.9,
    "test_controllers.py::test_tracking_form_keeps_H_s_decreasing_on_a_moving_path": 2.8,
    "test_control_speed.py::test_the_compiled_laws_are_their_interpreted_kernels_bit_for_bit": 2.8,
    "test_qgc_connect.py::test_the_modes_monitor_makes_qgc_walk_the_list_again_with_the_same_result": 2.7,
    "test_ground.py::test_signing_key_on_both_sides_arms_without_key_is_refused": 2.6,
    "test_observer_speed.py::test_the_compiled_predictions_are_the_interpreted_ones_bit_for_bit": 2.6,
    "test_mavlink_links.py::test_non_loopback_links_are_refused_without_allow_remote": 2.6,
    "test_mavlink_standard.py::test_without_a_receiver_there_is_no_gps": 2.6,
    "test_controllers.py::test_backstepping_tracks_in_ideal_conditions": 2.5,
    "test_ground_display.py::test_live_view_shows_battery_and_gnss": 2.3,
    "test_mavlink_vehicle.py::test_mission_round_trip": 2.2,
    "test_mavlink_standard.py::test_current_mode_only_where_the_protocol_is_used": 2.2,
    "test_mcap.py::test_auv_sim_writes_uncompressed_chunks_unless_asked": 2.2,
}


def measured_s(item) -> float:
    """The test's measured seconds (a parametrized test's cases: the test's entry)."""
    return MEASURED_S.get(f"{Path(str(item.fspath)).name}::{item.name.split('[')[0]}", DEFAULT_S)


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
    """Compile the kernels of a closed-loop run (the plant's, the observers', the laws':
    auv/batch/warm.py, in two processes) into numba's cache before any test (about 16 s on a
    fresh clone, 2 s when they are there already): otherwise on a cold cache every process of
    the first tests would interpret them while its own child compiles them (auv/jit.py), and
    tests/test_plant_jit.py tests that path on a cache of its own. Before the workers start:
    run while they start and collect, it took 32 s instead of 16 in a clean CI run (their
    first imports write the bytecode of every module), and the run as long as before."""
    import os
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-m", "auv.batch.warm", "--jobs", "2"],
                       env={**os.environ, "AUV_JIT": "wait"}, timeout=600, cwd=str(ROOT))
    if r.returncode != 0:
        raise pytest.UsageError(f"the kernels' warm-up (python -m auv.batch.warm) failed: exit "
                                f"{r.returncode}")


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
