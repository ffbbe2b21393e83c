# An arm that already runs ros2_control (Cybopal, or any arm with a joint_trajectory_controller),
# single arm, 30 Hz chunks. Ready to edit: every value to fill in reads FILL_ME, and the start-up
# refuses the file (one line naming each key) until none is left. docs/robots.md explains each
# setting and the controller settings that suit the stream.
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
      backend: ros2_control
      workspace_min: [0.1, -0.5, -0.17]    # m, arm base frame: measure your table and fixtures
      workspace_max: [0.7, 0.5, 0.6]
      ros2_control:
        urdf_path: "FILL_ME"               # the arm's URDF, for the pinocchio IK
        ee_frame: "FILL_ME"                # URDF frame whose pose is the end-effector pose
        controller_topic: /joint_trajectory_controller/joint_trajectory
        joint_states_topic: /joint_states
        gripper_topic: ""                  # std_msgs/Float64 gripper command topic; "" = no gripper
        point_fields: accelerations
        lookahead_points: 2
    policy:                  # policy_node (hermite_vla_ros/stack/config.py: PolicyNodeConfig)
      backend: local         # local (checkpoint in-process) | remote (policy server)
      checkpoint: "FILL_ME"   # a camera checkpoint directory trained for this arm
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
