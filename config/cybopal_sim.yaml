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
        grasp_assist: true
