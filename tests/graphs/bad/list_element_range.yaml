# Elements of list parameters outside their range: a joint beyond one turn, a capsule 12 m long.
graph: list-element-range
nodes:
  arm:
    op: test/arm
    params:
      joints: [0, -1.57, 7.5, -1.57, -1.57, 0]
      capsules:
        - - 0
          - 0
          - 0
          - 0
          - 12
          - 0
          - 0.01
