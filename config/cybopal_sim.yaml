# Cybopal stand-in: a 6-DoF arm (Unitree Z1 from example-robot-data, a labelled KINEMATIC
# stand-in; point driver.mujoco.urdf_path at the vendor URDF) on the MuJoCo stand-in, 30 Hz.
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
      workspace_min: [0.105, -0.495, -0.165]    # 5 mm inside driver.workspace_min
      workspace_max: [0.695, 0.495, 0.595]    # 5 mm inside driver.workspace_max
    driver:
      backend: mujoco
      # the Z1 sits on a 0.15 m pedestal: the table top is at z = -0.15 in its base frame
      workspace_min: [0.1, -0.5, -0.17]
      workspace_max: [0.7, 0.5, 0.6]
      mujoco:
        robot: z1
        physics_hz: 600.0
        control_hz: 30.0
        clock: lockstep
        seed: 0
        cameras: [scene, wrist]
        camera_width: 96
        camera_height: 96
        camera_hz: 10.0
        grasp_assist: false
    policy:                  # policy_node (hermite_vla_ros/stack/config.py: PolicyNodeConfig)
      backend: local         # local (checkpoint in-process) | remote (policy server)
      checkpoint: ""         # "" = untrained checkpoint created on the fly (said in the output)
      device: cpu
      max_obs_age_s: 0.5     # reject observation parts older than this (s, sim time)
      torch_threads: 1       # CPU inference threads (more oversubscribe a shared CPU)
      seed: 0
    recorder:                # recorder_node (hermite_vla_ros/recorder/config.py)
      enabled: true
      bag_dir: bags
      split_size_mb: 512.0   # new .mcap file every 512 MiB (0 = off)
      split_duration_s: 0.0  # new .mcap file every N s of message time (0 = off)
      flush_interval_s: 1.0  # a crash loses at most this much (wall s)
      max_queue_mb: 256.0    # memory bound of the writer queue; overflow is dropped and counted
    run:                     # hermite-vla stack (hermite_vla_ros/stack/config.py: RunConfig)
      episodes: 1
      episode_timeout_s: 30.0  # sim s
      instruction: ""        # "" = the scene's instruction from /driver/reset_episode
      ready_timeout_s: 120.0
      settle_s: 1.0
      shutdown_timeout_s: 10.0
      stop_on_success: true
