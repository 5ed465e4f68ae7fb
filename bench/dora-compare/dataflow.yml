# dora-rs 1.1 side of the cross-process latency comparison. run.sh fills in the
# @...@ placeholders for each payload size and runs it with `dora run`.
#
# One message in flight: sender -> receiver (data), receiver -> sender (ack).
# `shared_memory_pool_size` is raised on both nodes so that every payload up to 40 MiB goes
# through dora's zero-copy shared-memory pool (the default pool is 8 MB, and a message that does
# not fit falls back to a heap copy).
nodes:
  - id: sender
    path: @TARGET@/release/dora-bench-sender
    inputs:
      ack: receiver/ack
    outputs:
      - data
    shared_memory_pool_size: @POOL@
    env:
      SIZE: "@SIZE@"
      COUNT: "@COUNT@"
  - id: receiver
    path: @TARGET@/release/dora-bench-receiver
    inputs:
      data: sender/data
    outputs:
      - ack
    shared_memory_pool_size: @POOL@
    env:
      SIZE: "@SIZE@"
      COUNT: "@COUNT@"
      WARMUP: "@WARMUP@"
      OUT: "@OUT@"
