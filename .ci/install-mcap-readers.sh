#!/usr/bin/env bash
# Installs the independent MCAP readers the recording tests use, pinned, in one venv:
#   mcap + mcap-protobuf-support (the Python reference reader, decodes Foxglove protobuf),
#   rerun-sdk (Rerun's MCAP importer, run headless).
# The venv is target/mcap-readers-venv unless CELLFLOW_MCAP_VENV names another folder; the
# tests find its python there (runtime/cli/tests/recording.rs).
set -euo pipefail
cd "$(dirname "$0")/.."
venv="${CELLFLOW_MCAP_VENV:-target/mcap-readers-venv}"
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check \
  mcap==1.6.0 mcap-protobuf-support==0.6.0 protobuf==7.37.0 rerun-sdk==0.41.0
"$venv/bin/python" -c "import mcap, mcap_protobuf, google.protobuf; print('mcap readers:', mcap.__version__ if hasattr(mcap, '__version__') else 'ok')"
