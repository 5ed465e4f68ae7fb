# yaml-language-server: $schema=../docs/graph.schema.json
# The bundled sample: replay the tiny synthetic TUM RGB-D sequence in graphs/data/tum_tiny
# (10 frames, 160x120, with labels and ground truth), print a line per frame, and write the
# frames back out as PNGs plus a TUM trajectory under <repo>/out/sample_replay/.
# Relative paths are resolved against this file's folder.
#
#   cargo run --release -p cellflow-cli -- run graphs/sample_replay.yaml
graph: sample-replay
nodes:
  camera:
    op: camera/replay
    params: { path: data/tum_tiny, fps: 15 }
  print:
    op: debug/print
    inputs:
      in: camera.rgbd
  save:
    op: io/write-files
    inputs:
      rgbd: print.out
    params: { dir: ../out/sample_replay }
