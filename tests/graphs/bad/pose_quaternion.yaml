# A pose whose quaternion is not of unit length (one 0.7071 too many).
graph: pose-quaternion
nodes:
  arm:
    op: test/arm
    params:
      tcp: [-0.4869, -0.10915, 0.431859, 0.7071, 0.7071, 0.7071, 0]
