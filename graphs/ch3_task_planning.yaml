# yaml-language-server: $schema=../docs/graph.schema.json
# Chapter 3 task planning (§3.2.3–3.2.4) on the simulated gear-pump cell of
# graphs/scenes/cell_ch3_tasks.yaml:
#   camera/sim (top-down global view) → vision/segment (level 4) → vision/marks (Set-of-Mark,
#   eqs. 3.15–3.18) → planner, coarse stage (eq. 3.20) → vision/roi-view (fine views of the
#   robots' zones, re-segmented at level 5 and re-marked, eqs. 3.8–3.10) → planner, fine stage
#   (eq. 3.21) → a grounded plan (eq. 3.23) or a refusal.
#
# The graph is acyclic, so roi-view makes fine views of every candidate ROI (the marks classed
# as robots) before the planner chooses among them (docs/decisions.md: "The planner node sees
# fine views of every candidate ROI, made upstream").
#
# Mark classes come from the simulator's ground truth (camera/sim `classes`), standing in for
# vision/lseg, which is not built yet: with LSeg, wire its class map to marks.classes and
# roi.classes instead.
#
# Offline by default: with no endpoint and no cassette the `planner` node plans with the OFFLINE
# planner (plan/offline's deterministic word matching of the task against mark classes, no
# reasoning; the plan's `planner` field and the log say "offline"). No cassette is bundled. Other
# ways to run it:
#   cellflow run graphs/ch3_task_planning.yaml                                   # offline planner
#   cellflow run graphs/ch3_task_planning.yaml --set planner.endpoint=URL --set planner.model=NAME \
#       --set planner.api_key_env=OPENAI_API_KEY                                 # a live model
#   ... --set planner.mode=record --set planner.cassette=ch3.jsonl               # live, recorded
#   cellflow run graphs/ch3_task_planning.yaml --set planner.cassette=ch3.jsonl  # replayed, no network
#
# `save` writes under <repo>/out/ch3_task_planning/ (NNNNNN = 000000, ...):
#   global_marked/, global_marks/   the marked global view (PNG) and its inventory (JSON)
#   fine_marked/, fine_marks/       one per candidate ROI, the inventory naming its parent mark
#   plan/ or refusal/             the plan (planner: coarse-to-fine (...) or offline (...))
#   trace/                          every stage's system prompt, prompt, reply and rejections
#   instances/                      the simulator's instance ids (to score the plan's targets)
graph: ch3-task-planning
nodes:
  global:
    op: camera/sim
    params: { scene: scenes/cell_ch3_tasks.yaml, viewpoint: top-down, ground_truth: true }
  segment:
    op: vision/segment
    inputs:
      rgbd: global.rgbd
    params: { level: 4 }
  marks:
    op: vision/marks
    inputs:
      image: segment.image
      masks: segment.masks
      classes: global.classes
    params:
      class_names: [floor, wall, workstation, shelf, cabinet, table, agv, robot arm, charging station, loading zone,
                    gear pump base, gear pump housing, tool, fixture]
  roi:
    op: vision/roi-view
    inputs:
      rgbd: global.rgbd
      marks: marks.marks
      classes: global.classes
    params:
      roi_classes: [agv, robot arm]
      class_names: [floor, wall, workstation, shelf, cabinet, table, agv, robot arm, charging station, loading zone,
                    gear pump base, gear pump housing, tool, fixture]
      margin_fraction: 0.6
      margin_px: 48
      fine_level: 5
      long_side: 640
  planner:
    op: plan/coarse-to-fine
    inputs:
      global_image: marks.marked
      global_marks: marks.marks
      global_raw: segment.image
      fine_image: roi.view
      fine_marks: roi.marks
      fine_raw: roi.crop
      fine_labels: roi.labels
      global_depth: global.rgbd
    params:
      task: "Navigate the AGV to the loading zone and load gear pump base materials; the robot arm then picks a gear pump base for the assembly."
      constraints: [safety_clearance, precision_alignment, load_capacity_verification]
      # Empty endpoint and no cassette: the offline planner. The key is never written here, only
      # the name of the environment variable that holds it.
      endpoint: ""
      model: ""
      api_key_env: ""
  save:
    op: io/write-files
    inputs:
      global_marked: marks.marked
      global_marks: marks.marks
      fine_marked: roi.view
      fine_marks: roi.marks
      plan: planner.plan
      refusal: planner.refusal
      trace: planner.trace
      instances: global.instances
    params: { dir: ../out/ch3_task_planning, layout: sequence }
