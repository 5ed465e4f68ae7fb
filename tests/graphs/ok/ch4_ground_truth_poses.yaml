# yaml-language-server: $schema=../../../docs/graph.schema.json
# graphs/ch4_reconstruction.yaml with the ground-truth poses instead of estimated ones: no
# fragments node, the TSDF integrates camera.rgbd with the pose the sequence's groundtruth.txt
# gives each frame (frames without one are skipped with a warning); the poses are the
# sequence's own, so there is no trajectory.txt. The reference map that
# estimated poses are measured against (tests/ch4_reconstruction.rs: Chamfer <= 3 mm on clean
# frames at 3/512 m voxels). Relative paths resolve against this file.
#
#   cellflow run tests/graphs/ok/ch4_ground_truth_poses.yaml --set camera.path=DIR --set save.dir=OUT
graph: ch4-reconstruction-ground-truth-poses
nodes:
  camera:
    op: camera/replay
    params: { path: ../../../graphs/data/cell_small }
  tsdf:
    op: recon/tsdf
    inputs:
      frame: camera.rgbd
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
      min_vertices: 200
  obstacles:
    op: recon/obstacle-map
    inputs:
      mesh: mesh.mesh
    params: { resolution: 0.05, robot_diameter: 0.6, robot_height: 1.5, clearance: 0.05, up: z }
  save:
    op: io/write-files
    inputs:
      mesh: mesh.mesh
      objects: objects.objects
      obstacle_map: obstacles.grid
      obstacle_map_preview: obstacles.image
    params: { dir: ../../../out/ch4_ground_truth_poses, layout: latest }
