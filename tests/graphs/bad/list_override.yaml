# Checked with the --set arguments in list_override.set, one per line: list values after
# `--set` are YAML sequences too, and a problem points at the element in the argument.
graph: list-override
nodes:
  arm:
    op: test/arm
