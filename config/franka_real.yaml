# A real Franka (FR3 / Panda) through franky-control on libfranka, single arm, 30 Hz chunks.
# Ready to edit: every value to fill in reads FILL_ME, and the start-up refuses the file
# (one line naming each key) until none is left. docs/robots.md explains each setting.
/**:
  ros__parameters:
    chunk:
      T: 50
      W: 20
      K: 2
      rate_hz: 30.0
      arms: [arm]
      frame_id: base
    executor:                # chunk_executor_node (hermite_vla_ros/executor/config.py)
      blend: centred         # centred | ruckig | none | hermite | crossfade | ensemble (docs/executor.md, "Seams")
      blend_steps: 6         # seam transition length, chunk steps (capped at chunk.W; docs/executor.md, "Seams": sweep)
      blend_profile: landing # ruckig seam shape (and centred's fallback): landing | min_acceleration | min_jerk
      ensemble_decay: 0.1    # ACT weight exp(-m * i) per chunk of age (ensemble only)
      blend_from: commanded  # commanded | measured: where a ruckig/hermite seam starts
      control_rate_hz: 0.0   # 0 = chunk rate; up to 1000 Hz (interpolates between steps)
      interpolation: cubic   # cubic (C1) | linear translation between chunk steps
      autostart: false       # true: start once the first measured pose is seen (else /executor/start)
      latency_initial_s: 0.1
      latency_warmup_samples: 1   # first request->chunk latencies ignored (warm-up)
      latency_window: 10
      latency_quantile: 0.5
      request_margin_s: 0.02
      request_timeout_s: 1.0
      max_chunk_age_s: 1.0   # older observation stamp at arrival: rejected (stale)
      future_tolerance_s: 0.05
      min_remaining_steps: 2 # fewer unelapsed steps: rejected (too_late)
      max_step_translation_m: 0.02
      max_step_rotation_rad: 0.1
      max_velocity: [1.0, 1.0, 1.0, 2.0, 2.0, 2.0]          # x y z (m/s) roll pitch yaw (rad/s)
      max_acceleration: [8.0, 8.0, 8.0, 16.0, 16.0, 16.0]
      max_jerk: [3000.0, 3000.0, 3000.0, 6000.0, 6000.0, 6000.0]
      stop_max_acceleration: [1.0, 1.0, 1.0, 2.0, 2.0, 2.0]  # watchdog / stop deceleration
      stop_max_jerk: [10.0, 10.0, 10.0, 20.0, 20.0, 20.0]
      workspace_min: [0.155, -0.595, -0.015]    # 5 mm inside driver.workspace_min
      workspace_max: [0.845, 0.595, 0.795]    # 5 mm inside driver.workspace_max
      history_s: 5.0
      late_tick_factor: 2.0   # a tick later than this many periods: resend the held command, resume from rest
      diagnostics_period_s: 0.5
    model:
      variant: reg
      basis: hermite
      cameras: [scene, wrist]
      image_size: [96, 96]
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
      backend: franka
      workspace_min: [0.15, -0.6, -0.02]   # m, robot base frame: measure your table and fixtures
      workspace_max: [0.85, 0.6, 0.8]
      franka:
        host: "FILL_ME"                    # FCI IP address of the robot's control box
        realtime: enforce                  # ignore only without a PREEMPT_RT kernel
        relative_dynamics_factor: 0.3      # fraction of the robot's limits franky may use
        gripper: true                      # a Franka Hand is attached
        stream_form: lookahead
    policy:                  # policy_node (hermite_vla_ros/stack/config.py: PolicyNodeConfig)
      backend: local         # local (checkpoint in-process) | remote (policy server)
      checkpoint: "FILL_ME"   # a camera checkpoint directory (the bundled one needs simulator state)
      device: cpu
      max_obs_age_s: 0.5     # reject observation parts older than this (s, sim time)
      torch_threads: 1       # CPU inference threads (more oversubscribe a shared CPU)
      seed: 0
    server:                  # hermite-vla serve + remote client (policy_server/server/config.py)
      host: 127.0.0.1        # loopback unless told otherwise
      port: 8000
      api_key_env: HERMITE_VLA_API_KEY   # auth on when this env var holds a key
      max_frame_bytes: 8388608           # larger requests refused (close 1009), bytes
      max_clients: 8
      max_batch: 1           # micro-batch concurrent requests into one forward pass (1 = off)
      max_wait_ms: 2.0
      inference_threads: 1
      client:                # policy_node's remote backend
        url: ws://127.0.0.1:8000
        connect_timeout_s: 5.0
        connect_retries: 5   # bounded, exponential back-off from backoff_s to backoff_max_s
        backoff_s: 0.1
        backoff_max_s: 2.0
        request_timeout_s: 5.0
        # key_map: [images/scene=observation/image, state=observation/state]  # openpi servers
    recorder:                # recorder_node (hermite_vla_ros/recorder/config.py)
      enabled: true
      bag_dir: bags
      split_size_mb: 512.0   # new .mcap file every 512 MiB (0 = off)
      split_duration_s: 0.0  # new .mcap file every N s of message time (0 = off)
      flush_interval_s: 1.0  # a crash loses at most this much (wall s)
      max_queue_mb: 256.0    # memory bound of the writer queue; overflow is dropped and counted
    run:                     # hermite-vla stack (hermite_vla_ros/stack/config.py: RunConfig)
      episodes: 1
      episode_timeout_s: 60.0  # sim s (the scripted expert needs about 22 s)
      instruction: ""        # "" = the scene's instruction from /driver/reset_episode
      ready_timeout_s: 120.0
      settle_s: 1.0
      shutdown_timeout_s: 10.0
      stop_on_success: true
