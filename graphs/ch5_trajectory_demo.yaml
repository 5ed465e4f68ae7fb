# yaml-language-server: $schema=../docs/graph.schema.json
# Chapter 5 back end on one machine: replay an affordance-labelled cloud of a hammer
# held by a UR5 and a nail on a table → key geometric elements → pre-contact pose → hammering
# trajectory (approach, Algorithm 1, retreat) → safety gate (IK, limits, collision with the
# table and a post) → RTDE sink streaming it to the UR controller simulator on 127.0.0.1, which
# moves the simulated arm. `record` writes the accepted trajectory, the pre-contact pose and the
# arm's RobotState (latest) under <repo>/out/ch5_trajectory_demo/.
#
# The sample data (graphs/data/ch5) comes from
#   cargo run -p cellflow-robot --example ch5_sample_data -- graphs/data/ch5/hammer_and_nail.ply
# which also prints `tcp_observed` (the simulator's home TCP) and the hammer's capsules.
# World frame = robot base frame: the sink takes base-frame poses, the gate's output is in world.
#
#   cargo run --release -p cellflow-cli -- run graphs/ch5_trajectory_demo.yaml
# `arm` ends after the trajectory is done; the simulator keeps serving until Ctrl-C.
graph: ch5-trajectory-demo
nodes:
  cloud:
    op: io/read-ply
    params: { path: data/ch5/hammer_and_nail.ply }
  geometry:
    op: manipulation/geometry
    inputs:
      cloud: cloud.cloud
    params:
      function: hammer
      tcp_observed: [-0.4869, -0.10915, 0.431859, 0.7071067811865476, 0.7071067811865476, 0, 0]
  contact:
    op: manipulation/contact-pose
    inputs:
      elements: geometry.elements
    params: { affordance: hammer, gap: 0.05 }
  trajectory:
    op: manipulation/trajectory
    inputs:
      elements: contact.elements
    params: { drive_depth: 0.01, speed: 0.1, approach_speed: 0.1, standoff: 0.05, retreat: 0.05 }
  safety:
    op: robot/safety
    inputs:
      trajectory: trajectory.trajectory
    params:
      model: ur5
      start_joints: [0, -1.5707963267948966, 1.5707963267948966, -1.5707963267948966, -1.5707963267948966, 0]
      scene: data/ch5/scene.yaml
      # Handle and head of the hammer in the TCP frame (from the generator).
      tool_capsules:
        - [0, -0.06, 0.03, 0, 0.12, 0.03, 0.012]
        - [0, 0.135, 0.025, 0, 0.135, 0.075, 0.015]
      collision_margin: 0.01
  sim:
    op: robot/ur-sim
    params: { host: 127.0.0.1, rtde_port: 39004, script_port: 39003, dashboard_port: 39999, model: ur5 }
  arm:
    op: robot/ur-rtde
    inputs:
      trajectory: safety.accepted
    params: { host: 127.0.0.1, rtde_port: 39004, script_port: 39003, finish_after: 1 }
  record:
    op: io/write-files
    inputs:
      trajectory: safety.accepted
      pre_contact: contact.pose
      state: arm.state
    params: { dir: ../out/ch5_trajectory_demo, layout: latest }
