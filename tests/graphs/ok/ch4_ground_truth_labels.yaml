# yaml-language-server: $schema=../../../docs/graph.schema.json
# graphs/ch4_reconstruction.yaml with the simulator's ground-truth labels (the sequence's
# labels/ folder, carried inside the frames) instead of vision/lseg: the reference that the
# LSeg-labelled map is compared with (per-vertex label accuracy, objects found). Same poses
# (estimated by recon/fragments, sent on fragments.pose), same TSDF, mesh and objects.
# Relative paths resolve against this file.
#
#   cellflow run tests/graphs/ok/ch4_ground_truth_labels.yaml
graph: ch4-reconstruction-ground-truth-labels
nodes:
  camera:
    op: camera/replay
    params: { path: ../../../graphs/data/cell_small }
  fragments:
    op: recon/fragments
    inputs:
      frame: camera.rgbd
    # Thesis / Open3D system defaults: fragments of 100 frames, keyframes every 5th,
    # registration voxel 0.05 m. On the bundled 100 frames (one fragment): ATE RMSE 4.3 mm
    # against groundtruth.txt; 25-frame fragments (4 fragments + the second stage) run in 60 %
    # of the CPU time but gave 13.7 mm.
    params: { frames_per_fragment: 100, keyframe_interval: 5, voxel: 0.05, init_from_ground_truth: true }
  tsdf:
    op: recon/tsdf
    inputs:
      frame: fragments.frame
      pose: fragments.pose
    # 3/512 m voxels (Open3D's reconstruction system: a 3 m cube at 512³), 0.04 m truncation
    # (the thesis' tsdf_trunc), depth 0.3–3 m.
    params: { voxel: 0.005859375, trunc: 0.04, depth_min: 0.3, depth_max: 3.0 }
  mesh:
    op: recon/mesh
    inputs:
      mesh: tsdf.mesh
    params: { min_component: 100 }
  objects:
    op: recon/objects
    inputs:
      mesh: mesh.mesh
    params:
      classes: [floor, wall, workstation, shelf, cabinet, table, chair, agv]
      skip_classes: [floor, wall]
      gap: 0.05
      # An instance needs 2000 mesh vertices, about 0.07 m² of surface at 3/512 m voxels
      # (a 26 cm square): smaller pieces are label noise, not furniture. On the bundled cell
      # the smallest true instance has 12 272 (LSeg labels) or 15 989 (ground truth);
      # with LSeg labels this drops 9 of the 14 spurious instances that 200 kept.
      min_vertices: 2000
  obstacles:
    op: recon/obstacle-map
    inputs:
      mesh: mesh.mesh
    params: { resolution: 0.05, robot_diameter: 0.6, robot_height: 1.5, clearance: 0.05, up: z }
  save:
    op: io/write-files
    inputs:
      mesh: mesh.mesh
      # The fragments' estimate, one pose per frame.
      trajectory: fragments.trajectory
      fragments_report: fragments.report
      objects: objects.objects
      obstacle_map: obstacles.grid
      obstacle_map_preview: obstacles.image
    params: { dir: ../../../out/ch4_ground_truth_labels, layout: latest }
