# yaml-language-server: $schema=../../../docs/graph.schema.json
# Timers are their own nodes in drawings; two inputs on the same period share one.
graph: timers
nodes:
  heartbeat:
    op: debug/print
    inputs: { in: timer/hz/30 }
  slow:
    op: debug/print
    inputs: { in: timer/2s }
  log:
    op: io/write-files
    params: { dir: out/ticks, layout: latest }
    inputs:
      fast: heartbeat.out
      slow: slow.out
      direct: timer/hz/30
