#!/usr/bin/env bash
# cellflow's mark renderer and supervision's annotators on the same masks, in one run:
# builds the example, creates the pinned venv if $SV is not set, prints both tables.
#   tools/supervision_anchor/run.sh [VIEWS_DIR]     (VIEWS_DIR: camera's sim_views output)
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
cd "$root"
if [ -z "${SV:-}" ]; then
  SV="$root/target/supervision-venv"
  if [ ! -x "$SV/bin/python" ]; then
    python3 -m venv "$SV"
    "$SV/bin/pip" install -q -r "$here/requirements.txt"
  fi
fi
params="$(mktemp -d)/marks.json"
views=()
if [ $# -ge 1 ]; then views=(--views "$1"); fi
cargo run -q --release -p cellflow-vision --example marks_speed -- "${views[@]}" --write "$params"
"$SV/bin/python" "$here/bench.py" "$params"
