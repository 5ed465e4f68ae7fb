# yaml-language-server: $schema=../../../docs/graph.schema.json
# The sample pipeline: replay an RGB-D sequence, print a line per frame, write the frames.
graph: replay-print-write
description: "camera/replay -> debug/print -> io/write-files"
nodes:
  files:
    op: io/write-files
    params: { dir: out/frames, layout: sequence }
    inputs:
      frames: { from: print.out, queue: 8, policy: block }
  print:
    op: debug/print
    params: { every: 10 }
    inputs:
      in: { from: camera.rgbd, queue: 2, policy: drop-oldest }
    on_error: stop-graph
  camera:
    op: camera/replay
    params: { path: data/seq, fps: 15 }
