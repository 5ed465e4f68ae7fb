# The manufacturing cell of chapter 3's task planning (§3.3.2): a gear-pump assembly bench with a
# robot arm, and an AGV bay with a charging station and a loading zone where a pallet of gear pump
# base materials waits. Every object the tasks name is its own class, so that camera/sim's
# ground truth says which object a plan's target pixel lands on.
#
#   cellflow run graphs/ch3_task_planning.yaml
name: cell_ch3_tasks
classes: [floor, wall, workstation, shelf, cabinet, table, agv, robot arm, charging station, loading zone,
          gear pump base, gear pump housing, tool, fixture]
room: { size: [6.0, 5.0], height: 2.6 }
objects:
  - name: workstation
    class: workstation
    colour: [200, 120, 40]
    texture: checker
    parts:
      - box: { min: [0.2, 3.9, 0.0], max: [2.6, 4.8, 0.9] }       # bench
      - box: { min: [0.3, 4.7, 0.9], max: [2.5, 4.8, 1.5] }       # back panel
  - name: robot_arm
    class: robot arm
    colour: [235, 235, 240]
    texture: noise
    parts:
      - cylinder: { centre: [1.45, 4.55], radius: 0.1, z: [0.9, 1.3] }     # base and shoulder
      - box: { min: [0.9, 4.5, 1.3], max: [1.5, 4.6, 1.38] }                # upper arm over the bench
      - box: { min: [0.85, 4.3, 1.2], max: [0.95, 4.55, 1.3] }              # forearm and wrist
  - name: gear_pump_base_bench
    class: gear pump base
    colour: [40, 70, 210]
    texture: noise
    parts:
      - box: { min: [0.45, 4.0, 0.9], max: [0.8, 4.25, 1.02] }
  - name: housing
    class: gear pump housing
    colour: [150, 150, 165]
    texture: stripes
    parts:
      - cylinder: { centre: [1.15, 4.12], radius: 0.09, z: [0.9, 1.08] }
  - name: fixture
    class: fixture
    colour: [60, 170, 90]
    texture: noise
    parts:
      - box: { min: [1.7, 3.98, 0.9], max: [2.2, 4.4, 0.94] }
  - name: screwdriver
    class: tool
    colour: [240, 40, 40]
    texture: noise
    parts:
      - box: { min: [2.3, 4.05, 0.9], max: [2.48, 4.12, 0.95] }       # grip
      - box: { min: [2.3, 4.12, 0.91], max: [2.33, 4.3, 0.93] }       # blade
  - name: shelf
    class: shelf
    colour: [90, 160, 70]
    texture: stripes
    parts:
      - box: { min: [5.5, 1.5, 0.0], max: [5.9, 1.55, 1.8] }
      - box: { min: [5.5, 3.0, 0.0], max: [5.9, 3.05, 1.8] }
      - box: { min: [5.5, 1.55, 0.4], max: [5.9, 3.0, 0.45] }
      - box: { min: [5.5, 1.55, 0.9], max: [5.9, 3.0, 0.95] }
      - box: { min: [5.5, 1.55, 1.4], max: [5.9, 3.0, 1.45] }
  - name: cabinet
    class: cabinet
    colour: [70, 90, 180]
    texture: noise
    parts:
      - box: { min: [4.2, 4.3, 0.0], max: [5.4, 4.9, 1.4] }
  - name: table
    class: table
    colour: [150, 100, 60]
    texture: stripes
    parts:
      - box: { min: [3.2, 2.2, 0.7], max: [4.4, 3.0, 0.75] }
      - box: { min: [3.25, 2.25, 0.0], max: [3.35, 2.35, 0.7] }
      - box: { min: [4.25, 2.25, 0.0], max: [4.35, 2.35, 0.7] }
      - box: { min: [3.25, 2.85, 0.0], max: [3.35, 2.95, 0.7] }
      - box: { min: [4.25, 2.85, 0.0], max: [4.35, 2.95, 0.7] }
  - name: agv
    class: agv
    colour: [230, 200, 40]
    texture: checker
    parts:
      - box: { min: [1.0, 0.6, 0.05], max: [1.9, 1.25, 0.35] }      # chassis
      - cylinder: { centre: [1.45, 0.92], radius: 0.16, z: [0.35, 0.55] }   # lidar mast
  - name: charging_station
    class: charging station
    colour: [30, 190, 210]
    texture: noise
    parts:
      - box: { min: [0.3, 0.55, 0.0], max: [0.75, 1.3, 0.03] }      # floor plate
      - box: { min: [0.3, 0.55, 0.03], max: [0.42, 1.3, 0.45] }     # charger column
  - name: loading_zone
    class: loading zone
    colour: [200, 60, 190]
    texture: noise
    parts:
      - box: { min: [2.2, 0.45, 0.0], max: [3.3, 1.45, 0.01] }
  - name: gear_pump_pallet
    class: gear pump base
    colour: [40, 70, 210]
    texture: noise
    parts:
      - box: { min: [2.45, 0.65, 0.01], max: [2.95, 1.15, 0.2] }
camera:
  width: 640
  height: 480
  frames: 1
  fps: 30
  path:
    orbit: { centre: [3.0, 2.6], radius: 0.5, height: 1.4, pitch_deg: 25, start_deg: -90, sweep_deg: 360, facing: outward }
  viewpoints:
    # The arm's wrist camera over the front of the bench, looking down at the parts.
    arm: { position: [1.3, 3.3, 1.9], look_at: [1.3, 4.2, 0.95] }
sensor: { depth_scale: 5000, noise_k: 0.0015, dropout: 0.005, edge_holes: 0.5, edge_jump: 0.08, depth_min: 0.3, depth_max: 8.0, colour_noise: 0.0, seed: 7 }
