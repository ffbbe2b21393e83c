# ARX dual-arm stand-in: two 6-DoF arms (Unitree Z1 from example-robot-data, a labelled
# KINEMATIC stand-in for the ARX X5 pair) on the MuJoCo stand-in; one 14-D chunk (left, right).
/**:
  ros__parameters:
    chunk:
      T: 50
      W: 20
      K: 2
      rate_hz: 30.0
      arms: [left, right]
      frame_id: base
    executor:                # chunk_executor_node (hermite_vla_ros/executor/config.py)
      workspace_min: [-0.195, -0.895, -0.165]    # 5 mm inside driver.workspace_min
      workspace_max: [0.695, 0.895, 0.595]    # 5 mm inside driver.workspace_max
    driver:
      backend: mujoco
      # each Z1 sits on a 0.15 m pedestal: the table top is at z = -0.15 in its base frame
      workspace_min: [-0.2, -0.9, -0.17]
      workspace_max: [0.7, 0.9, 0.6]
      mujoco:
        robot: z1
        arm_spacing_m: 0.4
        physics_hz: 600.0
        control_hz: 30.0
        clock: lockstep
        seed: 0
        cameras: [scene, wrist]
        camera_width: 96
        camera_height: 96
        camera_hz: 10.0
        grasp_assist: false
