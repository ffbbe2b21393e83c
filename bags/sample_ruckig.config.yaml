/**:
  ros__parameters:
    chunk:
      T: 50
      W: 20
      K: 2
      rate_hz: 30.0
      arms:
      - arm
      frame_id: base
    executor:
      blend: ruckig
      blend_steps: 6
      blend_profile: landing
      ensemble_decay: 0.1
      blend_from: commanded
      control_rate_hz: 0.0
      interpolation: cubic
      autostart: false
      latency_initial_s: 0.1
      latency_warmup_samples: 1
      latency_window: 10
      latency_quantile: 0.5
      request_margin_s: 0.02
      request_timeout_s: 1.0
      max_chunk_age_s: 1.0
      future_tolerance_s: 0.05
      min_remaining_steps: 2
      max_step_translation_m: 0.02
      max_step_rotation_rad: 0.1
      max_velocity:
      - 1.0
      - 1.0
      - 1.0
      - 2.0
      - 2.0
      - 2.0
      max_acceleration:
      - 8.0
      - 8.0
      - 8.0
      - 16.0
      - 16.0
      - 16.0
      max_jerk:
      - 3000.0
      - 3000.0
      - 3000.0
      - 6000.0
      - 6000.0
      - 6000.0
      stop_max_acceleration:
      - 1.0
      - 1.0
      - 1.0
      - 2.0
      - 2.0
      - 2.0
      stop_max_jerk:
      - 10.0
      - 10.0
      - 10.0
      - 20.0
      - 20.0
      - 20.0
      workspace_min:
      - 0.155
      - -0.595
      - -0.015
      workspace_max:
      - 0.845
      - 0.595
      - 0.795
      history_s: 5.0
      late_tick_factor: 2.0
      diagnostics_period_s: 0.5
    model:
      variant: reg
      basis: hermite
      cameras:
      - scene
      - wrist
      image_size:
      - 96
      - 96
      d_model: 128
      expert_layers: 3
      lambda_hermite: 10.0
      bins: 256
      flow_steps: 10
      train:
        steps: 3000
        batch_size: 32
        lr: 0.0003
        warmup_steps: 100
        seed: 0
    driver:
      backend: mujoco
      workspace_min:
      - 0.15
      - -0.6
      - -0.02
      workspace_max:
      - 0.85
      - 0.6
      - 0.8
      mujoco:
        robot: panda
        physics_hz: 600.0
        control_hz: 30.0
        clock: lockstep
        seed: 0
        cameras:
        - scene
        - wrist
        camera_width: 96
        camera_height: 96
        camera_hz: 10.0
        grasp_assist: false
    policy:
      backend: local
      checkpoint: models/franka_sim_state_ch
      device: cpu
      max_obs_age_s: 0.5
      torch_threads: 1
      seed: 0
    server:
      host: 127.0.0.1
      port: 8000
      api_key_env: HERMITE_VLA_API_KEY
      max_frame_bytes: 8388608
      max_clients: 8
      max_batch: 1
      max_wait_ms: 2.0
      inference_threads: 1
      client:
        url: ws://127.0.0.1:8000
        connect_timeout_s: 5.0
        connect_retries: 5
        backoff_s: 0.1
        backoff_max_s: 2.0
        request_timeout_s: 5.0
    recorder:
      enabled: true
      bag_dir: bags
      split_size_mb: 0.0
      split_duration_s: 0.0
      flush_interval_s: 1.0
      max_queue_mb: 256.0
      topics:
      - /arm/ee_command
      - /arm/ee_pose
      - /arm/gripper_command
      - /arm/gripper_state
      - /action_chunk
      - /executor/seam
      - /executor/chunk_request
      - /episode
      - /diagnostics
      - /task/status
      - /instruction
      - /joint_states
    run:
      episodes: 1
      episode_timeout_s: 60.0
      instruction: ''
      ready_timeout_s: 120.0
      settle_s: 1.0
      shutdown_timeout_s: 10.0
      stop_on_success: true
