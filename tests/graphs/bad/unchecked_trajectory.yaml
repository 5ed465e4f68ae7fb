# A planned trajectory wired straight to the arm, past the safety gate: the arm takes only
# what `robot/safety` checked.
graph: unchecked-trajectory
nodes:
  cloud:
    op: io/read-ply
    params: { path: data/cloud.ply }
  geometry:
    op: manipulation/geometry
    inputs: { cloud: cloud.cloud }
    params: { function: hammer }
  contact:
    op: manipulation/contact-pose
    inputs: { elements: geometry.elements }
    params: { affordance: hammer }
  trajectory:
    op: manipulation/trajectory
    inputs: { elements: contact.elements }
  arm:
    op: robot/ur-rtde
    inputs:
      trajectory: trajectory.trajectory
