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
