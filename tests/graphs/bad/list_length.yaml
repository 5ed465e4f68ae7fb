# List parameters with the wrong number of elements: a joint is missing, a capsule row is short.
graph: list-length
nodes:
  arm:
    op: test/arm
    params:
      joints: [0, -1.57, 1.57, -1.57, -1.57]
      classes: []
      capsules:
        - [0, -0.06, 0.03, 0, 0.12, 0.03, 0.012]
        - [0, 0.135, 0.025, 0, 0.135, 0.075]
