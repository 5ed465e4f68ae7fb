# Keys reserved for later versions of the format are rejected, not ignored.
graph: unsupported-field
nodes:
  camera:
    op: camera/replay
    params: { path: data/seq }
    machine: agv
