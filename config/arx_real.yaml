# A real ARX dual-arm platform (two X5 arms) on the vendor SDK arx5-interface, one 14-D chunk
# (left, right). Ready to edit: every value to fill in reads FILL_ME, and the start-up refuses
# the file (one line naming each key) until none is left. docs/robots.md explains each setting.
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
      backend: arx
      workspace_min: [-0.2, -0.9, -0.17]   # m, each arm's base frame: measure your table
      workspace_max: [0.7, 0.9, 0.6]
      arx:
        model: "FILL_ME"                   # SDK robot model, e.g. X5 or L5
        interfaces: ["FILL_ME", "FILL_ME"] # CAN interface per arm, in chunk.arms order (left, right)
        preview_time_s: 0.05
    policy:
      backend: local
      checkpoint: "FILL_ME"   # a checkpoint directory trained for these two arms
