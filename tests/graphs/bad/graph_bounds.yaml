# Numbers the engine itself takes from a graph file, beyond their bounds: each is a diagnostic,
# none overflows a duration or an allocation.
graph: graph-bounds
nodes:
  files:
    op: io/write-files
    params: { dir: out }
    process: writer
    restart: { policy: on-failure, max_restarts: 2.5, window_s: 1e300, backoff_ms: -1, max_backoff_ms: 1e12 }
    inputs:
      slow: timer/hz/1e-300
      fast: timer/5us
      long: timer/99999999999999999999999s
      deep: { from: timer/1s, queue: 9223372036854775807 }
      spin: { from: timer/1s, spin_us: 1e300 }
