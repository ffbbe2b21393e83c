# Franka (panda) on the MuJoCo stand-in, single arm, real-robot chunking (T=50, W=20, 30 Hz).
/**:
  ros__parameters:
    chunk:
      T: 50
      W: 20
      K: 2
      rate_hz: 30.0
      arms: [arm]
      frame_id: base
