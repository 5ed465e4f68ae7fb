# Lists written the old way, as comma strings: each needs to be a YAML sequence.
graph: list-comma-string
nodes:
  arm:
    op: test/arm
    params:
      joints: "0, -1.5707963267948966, 1.5707963267948966, -1.5707963267948966, -1.5707963267948966, 0"
      classes: floor,wall
      capsules: "0, -0.06, 0.03, 0, 0.12, 0.03, 0.012; 0, 0.135, 0.025, 0, 0.135, 0.075, 0.015"
