# Two arms on the MuJoCo stand-in: one 14-D chunk (left arm's 7 channels, then right's).
/**:
  ros__parameters:
    chunk:
      T: 50
      W: 20
      K: 2
      rate_hz: 30.0
      arms: [left, right]
      frame_id: base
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
      backend: mujoco
      workspace_min: [-0.2, -0.9, -0.02]
      workspace_max: [0.85, 0.9, 0.8]
      mujoco:
        robot: panda
        arm_spacing_m: 0.9
        physics_hz: 600.0
        control_hz: 30.0
        clock: lockstep
        seed: 0
        cameras: [scene, wrist]
        camera_width: 96
        camera_height: 96
        camera_hz: 10.0
        grasp_assist: true
