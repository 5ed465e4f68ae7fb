# yaml-language-server: $schema=../docs/graph.schema.json
# The bundled sample in three OS processes: the camera, the printer and
# the writer each run in a process of their own, started and watched by the supervisor; the two
# edges between them go through shared memory (iceoryx2). A crash of the printer process
# restarts it (on-failure) while the camera and the writer keep running.
#
#   cargo run --release -p cellflow-cli -- supervise graphs/sample_processes.yaml
graph: sample-processes
nodes:
  camera:
    op: camera/replay
    params: { path: data/tum_tiny, fps: 15 }
    process: camera
  print:
    op: debug/print
    inputs:
      in: camera.rgbd
    process: viewer
    restart: on-failure
  save:
    op: io/write-files
    inputs:
      rgbd: print.out
    params: { dir: ../out/sample_processes }
    process: writer
