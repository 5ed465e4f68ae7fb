# yaml-language-server: $schema=../docs/graph.schema.json
# Chapter 3 perception (§3.2.3) on the simulated cell of graphs/scenes/cell_ch3.yaml, offline and
# without model weights: a global top-down view and the arm camera's local view of the
# workstation are segmented (vision/segment, levels 4 and 6), marked with numbered Set-of-Mark
# labels (vision/marks, eqs. 3.15-3.18), and the coarse marks' regions of interest get fine views
# (vision/roi-view, eqs. 3.8-3.10: crop, re-segment at level 5, re-mark). `save` writes the marked
# images (PNG) and their inventories (cellflow/MarkSet JSON) under <repo>/out/ch3_marks/, one
# file per message (NNNNNN = 000000, 000001, ...):
#   global_marked/, global_marks/   the global view (global_png/: the PNG bytes a VLM client takes)
#   local_marked/, local_marks/     the arm camera's view
#   roi_view/, roi_marks/           one per ROI (the fine inventory names its parent mark and crop)
#
#   cargo run --release -p cellflow-cli -- run graphs/ch3_marks.yaml
# The ROIs are the two largest coarse marks clear of the image border (`roi_largest`), the
# offline stand-in for the coarse planner's roi_ids; name marks with `roi_ids: [3, 6]` instead.
graph: ch3-marks
nodes:
  global:
    op: camera/sim
    params: { scene: scenes/cell_ch3.yaml, viewpoint: top-down }
  arm:
    op: camera/sim
    params: { scene: scenes/cell_ch3.yaml, viewpoint: arm }
  segment_global:
    op: vision/segment
    inputs:
      rgbd: global.rgbd
    params: { level: 4 }
  segment_local:
    op: vision/segment
    inputs:
      rgbd: arm.rgbd
    params: { level: 6 }
  marks_global:
    op: vision/marks
    inputs:
      image: segment_global.image
      masks: segment_global.masks
    params: { file_format: png }
  marks_local:
    op: vision/marks
    inputs:
      image: segment_local.image
      masks: segment_local.masks
  roi:
    op: vision/roi-view
    inputs:
      rgbd: global.rgbd
      marks: marks_global.marks
    # Level 5 on the fine views: a crop resampled ~3x at level 6 splits every checker square of
    # the AGV and the floor (170 marks on the AGV's view); level 5 keeps it readable (61).
    params: { roi_largest: 2, fine_level: 5, long_side: 640 }
  save:
    op: io/write-files
    inputs:
      global_marked: marks_global.marked
      global_marks: marks_global.marks
      global_png: marks_global.encoded
      local_marked: marks_local.marked
      local_marks: marks_local.marks
      roi_view: roi.view
      roi_marks: roi.marks
    params: { dir: ../out/ch3_marks, layout: sequence }
