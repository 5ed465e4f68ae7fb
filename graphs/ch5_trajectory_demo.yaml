# yaml-language-server: $schema=../docs/graph.schema.json
# Chapter 5 back end on one machine: replay an affordance-labelled cloud of a hammer
# held by a UR5 and a nail on a table → key geometric elements → pre-contact pose → hammering
# trajectory (approach, Algorithm 1, retreat) → safety gate (IK, limits, collision with the
# table and a post, timing) → the checked joint path → RTDE sink playing it back to the UR
# controller simulator on 127.0.0.1, which runs the sink's URScript program and moves the
# simulated arm. `record` writes the planned trajectory, the checked path and the pre-contact
# pose under <repo>/out/ch5_trajectory_demo/; `log` writes every RobotState of the arm as one
# line of state.jsonl.
#
# The sample data (graphs/data/ch5) comes from
#   cargo run -p cellflow-robot --example ch5_sample_data -- graphs/data/ch5/hammer_and_nail.ply
# which also prints `tcp_observed` (the simulator's home TCP) and the hammer's capsules.
# World frame = robot base frame here (`base_from_world` is the identity); the gate converts the
# planner's poses into the base frame once and hands the arm joints, in no frame.
#
#   cargo run --release -p cellflow-cli -- run graphs/ch5_trajectory_demo.yaml
# The graph ends by itself: `arm` after the trajectory is done, the simulator a second after its
# last client has gone.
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
      # The arm's measured state, fed back: the gate checks from where the arm really is. A
      # `latest` input holds only the newest state and never blocks the arm, so this edge may
      # close the cycle safety → arm → safety.
      state: { from: arm.state, policy: latest }
    params:
      model: ur5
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
    params: { host: 127.0.0.1, rtde_port: 39004, script_port: 39003, model: ur5, finish_after: 1 }
  record:
    op: io/write-files
    inputs:
      planned: trajectory.trajectory
      checked: safety.accepted
      pre_contact: contact.pose
    params: { dir: ../out/ch5_trajectory_demo, layout: latest }
  log:
    op: io/write-files
    inputs:
      state: arm.state
    params: { dir: ../out/ch5_trajectory_demo, layout: jsonl }
