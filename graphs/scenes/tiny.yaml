# The bundled sample graphs/data/tum_tiny for camera/sim: a box standing on a textured floor in
# front of a wall, seen by a camera 1 m above the floor that slides 0.6 m sideways while it
# keeps looking at the box. Ten 160x120 frames, clean sensor (exact depth).
#
#   cargo run --release -p cellflow-camera --example sim_to_tum -- graphs/scenes/tiny.yaml graphs/data/tum_tiny --clean
name: tiny
classes: [floor, wall, box]
room: { size: [3.0, 5.0], height: 2.0 }
objects:
  - name: box
    class: box
    colour: [180, 110, 60]
    texture: checker
    parts:
      - box: { min: [1.2, 2.0, 0.0], max: [1.8, 2.6, 0.8] }
camera:
  width: 160
  height: 120
  frames: 10
  fps: 30
  path:
    waypoints:
      - { position: [1.2, 0.0, 1.0], look_at: [1.5, 2.3, 0.4] }
      - { position: [1.8, 0.0, 1.0], look_at: [1.5, 2.3, 0.4] }
sensor: { depth_scale: 5000, noise_k: 0.0, dropout: 0.0, edge_holes: 0.0, colour_noise: 0.0, seed: 1 }
