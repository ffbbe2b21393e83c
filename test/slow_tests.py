"""The tests marked ``slow`` (conftest.py adds the mark; ``scripts/test.sh --quick`` leaves
them out): each took more than about 1.5 s on the 2-core machine (``pytest --durations``),
or starts a long training, a Ray cluster or a served model. A test module can also carry
``pytestmark = pytest.mark.slow`` itself; ``test_slow_list.py`` checks every name here exists.
"""
from __future__ import annotations

SLOW_FIXTURES = frozenset({
    "tiny_run",  # test_experiment.py: demos -> train -> eval, about two minutes
    "fleet",  # test_ray_serve.py: a Ray Serve fleet
    "ray_address",  # test_eval_ray.py: a local Ray cluster
})
"""A test using any of these fixtures is slow."""

SLOW: dict[str, frozenset[str]] = {m: frozenset(names.split()) for m, names in {
    "test_analysis_bags": "test_replay_shipped_none_bag test_view_shipped_bag "
                          "test_shipped_bags_are_small_and_analysable",
    "test_analysis_cli": "test_analyze_text_and_out_report test_compare_ratios_and_mann_whitney",
    "test_analysis_seam_bound": "test_a_centred_window_has_a_lower_bound_and_tight_limits_a_higher_one "
                                "test_the_bound_is_feasible_and_below_a_blend_meeting_the_same_limits",
    "test_analysis_seam_bound_bags": "test_replay_bound_and_sweep_print_the_bound "
                                     "test_no_strategy_beats_the_bound_at_its_own_smoothness "
                                     "test_every_seam_of_the_sample_bag_is_bounded_within_the_limits",
    "test_analysis_sweep": "test_replay_sweep_rows_and_plot",
    "test_bag_reader": "test_truncated_file_recovers_what_is_readable",
    "test_bench_report": "test_bench_cli_quick_section_json_and_markdown "
                         "test_cached_prompt_does_not_load_the_text_encoder "
                         "test_recorder_section_counts_what_it_fed",
    "test_braking": "test_reach_bounds_every_viable_braking",
    "test_checkpoint": "test_reg_training_checkpoint_keeps_aux_outside_the_inference_weights",
    "test_checkpoint_img_lang": "test_every_stand_in_instruction_is_served_from_the_checkpoints_embeddings",
    "test_checkpoint_bundled": "test_bundled_checkpoint_is_an_inference_export_for_franka_sim",
    "test_cli_spectrum": "test_spectrum_text_and_bad_input",
    "test_config_fuzz": "test_out_of_range_is_refused_naming_the_key",
    "test_demos_variability": "test_variability_is_seeded test_human_like_episode_still_does_the_task "
                              "test_dart_labels_are_clean_and_differ_from_executed_by_the_noise "
                              "test_tremor_amplitude_and_frequency_in_the_recorded_actions",
    "test_eval_ray": "test_ray_is_refused_for_the_stack_protocol",
    "test_eval_report": "test_cli_json_stdout_is_one_json_object test_cli_refuses_bad_options",
    "test_eval_sync": "test_expert_as_policy_reaches_sr_serial_and_parallel "
                      "test_bundled_checkpoint_two_episodes_and_rho_equals_analyze "
                      "test_state_observation_checkpoint_runs_without_cameras",
    "test_executor_after_tick": "test_after_tick_changes_no_command "
                                "test_seam_plans_leave_the_seam_tick",
    "test_executor_core": "test_seam_ratio_and_deviation_on_jumping_stream",
    "test_executor_fastrot": "test_rotation_rows_bit_exact",
    "test_executor_properties": "test_limits_hold_at_1_khz_on_a_real_clock "
                                "test_a_limiter_at_1_1x_the_limits_is_caught",
    "test_executor_real_clock": "test_jittered_ticks_keep_the_limits",
    "test_experiment": "test_reg_with_lambda_zero_trains_bit_identical_to_flow",
    "test_expert": "test_expert_completes_all_three_stages test_demos_command_writes_loadable_episodes",
    # every test on the franky_sim server: run back to back without the others between
    # (as the quick tier would), the workspace and planner tests crash in franky_sim's close
    # about every other run (SIGSEGV, FrankaDriver.close)
    "test_franka_driver": "test_streams_a_circle test_cartesian_path_reaches_pose "
                          "test_gripper_closes_and_opens "
                          "test_workspace_violation_faults_then_recovery_resumes "
                          "test_planner_rejection_becomes_fault_and_recovery_resumes",
    "test_franka_streaming": "test_default_stream_tracks_the_fast_circle_better_without_more_jerk",
    "test_heads_legacy_outputs": "test_old_checkpoints_give_bit_identical_outputs",
    "test_models_text": "test_the_encoder_child_process_gives_the_same_embedding_and_spares_the_parent",
    "test_package_layout": "test_ament_index_resolves_executables_like_ros2_run",
    "test_ray_serve": "test_autoscale_and_cli_argument_errors",
    "test_server_client": "test_client_reconnects_after_server_killed",
    "test_server_idle": "test_active_client_is_not_cut_even_when_inference_is_slower_than_the_timeout",
    "test_server_tls": "test_serve_cli_serves_wss_and_stops_cleanly",
    "test_task_experts": "test_each_task_expert_succeeds_19_of_20_in_sync "
                         "test_one_behaviour_passes_at_most_one_task_in_n",
    "test_train_ddp": "test_ddp_two_processes_match_single_process_and_resume_bit_exact",
    "test_training": "test_every_head_decreases_its_loss_and_overfits",
}.items()}
"""Test module (file stem) -> names of its slow test functions (every parametrisation)."""
