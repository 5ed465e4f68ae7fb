# The manufacturing cell of graphs/scenes/cell.yaml for chapter 3's perception: the same room
# and furniture, plus a tool workspace on the workstation bench (a toolbox, a motor to mount, a
# fixture plate with a screwdriver), and two fixed viewpoints for camera/sim: the built-in
# `top-down` global view and `arm`, a camera on the arm at the workstation looking at the bench.
#
#   cellflow run graphs/ch3_marks.yaml
name: cell_ch3
classes: [floor, wall, workstation, shelf, cabinet, table, chair, agv, tool, part, fixture]
room: { size: [6.0, 5.0], height: 2.6 }
objects:
  - name: workstation
    class: workstation
    colour: [200, 120, 40]
    texture: checker
    parts:
      - box: { min: [0.2, 3.9, 0.0], max: [2.0, 4.8, 0.9] }       # bench
      - box: { min: [0.3, 4.6, 0.9], max: [1.9, 4.8, 1.6] }       # back panel
  - name: shelf
    class: shelf
    colour: [90, 160, 70]
    texture: stripes
    parts:
      - box: { min: [5.5, 1.5, 0.0], max: [5.9, 1.55, 1.8] }      # side
      - box: { min: [5.5, 3.0, 0.0], max: [5.9, 3.05, 1.8] }      # side
      - box: { min: [5.5, 1.55, 0.4], max: [5.9, 3.0, 0.45] }     # boards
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
      - box: { min: [2.4, 1.2, 0.7], max: [3.8, 2.0, 0.75] }      # top
      - box: { min: [2.45, 1.25, 0.0], max: [2.55, 1.35, 0.7] }   # legs
      - box: { min: [3.65, 1.25, 0.0], max: [3.75, 1.35, 0.7] }
      - box: { min: [2.45, 1.85, 0.0], max: [2.55, 1.95, 0.7] }
      - box: { min: [3.65, 1.85, 0.0], max: [3.75, 1.95, 0.7] }
  - name: chair_1
    class: chair
    colour: [190, 40, 60]
    texture: checker
    parts:
      - box: { min: [2.6, 0.4, 0.0], max: [3.0, 0.8, 0.45] }      # seat block
      - box: { min: [2.6, 0.4, 0.45], max: [3.0, 0.48, 0.9] }     # back
  - name: chair_2
    class: chair
    colour: [190, 40, 60]
    texture: checker
    parts:
      - box: { min: [3.2, 0.4, 0.0], max: [3.6, 0.8, 0.45] }
      - box: { min: [3.2, 0.4, 0.45], max: [3.6, 0.48, 0.9] }
  - name: agv
    class: agv
    colour: [230, 200, 40]
    texture: checker
    parts:
      - box: { min: [0.6, 0.6, 0.05], max: [1.6, 1.3, 0.35] }     # chassis
      - cylinder: { centre: [1.1, 0.95], radius: 0.2, z: [0.35, 0.6] }   # lidar mast
      - cylinder: { centre: [0.75, 0.6], radius: 0.05, z: [0.0, 0.1] }   # wheels
      - cylinder: { centre: [1.45, 0.6], radius: 0.05, z: [0.0, 0.1] }
  - name: toolbox
    class: tool
    colour: [200, 40, 40]
    texture: noise
    parts:
      - box: { min: [0.35, 4.0, 0.9], max: [0.8, 4.3, 1.12] }
      - box: { min: [0.5, 4.12, 1.12], max: [0.65, 4.18, 1.17] }     # handle
  - name: motor
    class: part
    colour: [110, 120, 140]
    texture: stripes
    parts:
      - cylinder: { centre: [1.05, 4.2], radius: 0.1, z: [0.9, 1.1] }
      - cylinder: { centre: [1.05, 4.2], radius: 0.025, z: [1.1, 1.16] }  # shaft
  - name: fixture
    class: fixture
    colour: [60, 170, 90]
    texture: noise
    parts:
      - box: { min: [1.3, 3.98, 0.9], max: [1.85, 4.42, 0.94] }
  - name: screwdriver
    class: tool
    colour: [240, 210, 30]
    texture: noise
    parts:
      - box: { min: [1.42, 4.12, 0.94], max: [1.6, 4.17, 0.98] }       # grip
      - box: { min: [1.6, 4.135, 0.95], max: [1.75, 4.155, 0.965] }    # blade
camera:
  width: 640
  height: 480
  frames: 300
  fps: 30
  path:
    # The robot's camera turns once on the spot, looking outward at the cell.
    orbit: { centre: [3.0, 2.6], radius: 0.5, height: 1.4, pitch_deg: 25, start_deg: -90, sweep_deg: 360, facing: outward }
  viewpoints:
    # The arm's wrist camera over the front of the bench, 1 m above it, looking down at 45 degrees.
    arm: { position: [1.1, 3.25, 1.95], look_at: [1.1, 4.2, 0.95] }
sensor: { depth_scale: 5000, noise_k: 0.0015, dropout: 0.005, edge_holes: 0.5, edge_jump: 0.08, depth_min: 0.3, depth_max: 8.0, colour_noise: 0.0, seed: 7 }
