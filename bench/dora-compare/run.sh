#!/usr/bin/env bash
# Cross-process latency, cellflow (iceoryx2 shared memory) next to dora-rs 1.1, on this machine,
# in one run. Installs what it needs: a Python venv here with PyPI `dora-rs-cli==1.1.0` (the
# `dora` binary), the two dora nodes (this folder's own Cargo workspace) and `cellflow` (release).
#
#   bench/dora-compare/run.sh [SIZES]        SIZES default: 64,64KiB,1MiB,6MiB,40MiB
#
# Environment: MESSAGES (timed samples per size, default 1000; fewer for large payloads, see
# below), POOL (dora's shared_memory_pool_size, default 256MB), SPIN_US (how long cellflow's
# receiver polls before it sleeps, default 0 = the default of every edge), CELLFLOW_BIN (a
# `cellflow` binary to use instead of building the workspace's). Results land in ./results/.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
sizes="${1:-64,64KiB,1MiB,6MiB,40MiB}"
messages="${MESSAGES:-1000}"
pool="${POOL:-256MB}"
spin_us="${SPIN_US:-0}"
results="$here/results"
mkdir -p "$results"

echo "== installing dora-rs-cli 1.1.0 (venv in $here/.venv)"
if [[ ! -x "$here/.venv/bin/dora" ]]; then
    python3 -m venv "$here/.venv"
    "$here/.venv/bin/pip" install --quiet "dora-rs-cli==1.1.0"
fi
dora="$here/.venv/bin/dora"
"$dora" --version

echo "== building the dora nodes (dora-node-api 1.1.0) and cellflow (release)"
(cd "$here" && CARGO_TARGET_DIR="$here/target" cargo build --release --quiet)
if [[ -n "${CELLFLOW_BIN:-}" ]]; then
    cellflow="$CELLFLOW_BIN"
else
    (cd "$root" && cargo build --release --quiet -p cellflow-cli)
    cellflow="$root/target/release/cellflow"
fi

# Bytes of one size spelled like `64KiB`.
to_bytes() {
    local text="$1" number unit
    number="${text%%[!0-9]*}"
    unit="${text#"$number"}"
    case "$unit" in
        "" | B) echo "$number" ;;
        K | KiB) echo $((number << 10)) ;;
        M | MiB) echo $((number << 20)) ;;
        *) echo "unknown size unit in $text" >&2; exit 1 ;;
    esac
}

load_before="$(cut -d' ' -f1-3 /proc/loadavg)"
echo "== cellflow: cellflow bench --cross-process --sizes $sizes --messages $messages --spin-us $spin_us"
"$cellflow" bench --cross-process --json --sizes "$sizes" --messages "$messages" --throughput-messages 20000 \
    --spin-us "$spin_us" > "$results/cellflow.json"

dora_results=()
IFS=',' read -ra size_list <<< "$sizes"
for size_text in "${size_list[@]}"; do
    size="$(to_bytes "$size_text")"
    # The same budget as cellflow's benchmark: at most 4 GiB of payload per size, at least 50.
    count=$(( (4 << 30) / size )); (( count > messages )) && count=$messages; (( count < 50 )) && count=50
    warmup=$(( count / 10 )); (( warmup < 1 )) && warmup=1
    total=$(( count + warmup ))
    out="$results/dora-$size.json"
    rm -f "$out"
    sed -e "s|@TARGET@|$here/target|g" -e "s|@POOL@|$pool|g" -e "s|@SIZE@|$size|g" \
        -e "s|@COUNT@|$total|g" -e "s|@WARMUP@|$warmup|g" -e "s|@OUT@|$out|g" \
        "$here/dataflow.yml" > "$results/dataflow-$size.yml"
    echo "== dora: $size_text, $count samples"
    (cd "$results" && timeout 600 "$dora" run "dataflow-$size.yml" > "dora-$size.log" 2>&1) || {
        echo "dora run failed at $size_text; its log:" >&2
        tail -20 "$results/dora-$size.log" >&2
        exit 1
    }
    [[ -s "$out" ]] || { echo "dora wrote no result at $size_text (see $results/dora-$size.log)" >&2; exit 1; }
    dora_results+=("$out")
done

echo
{
    "$here/target/release/dora-bench-report" "$results/cellflow.json" "${dora_results[@]}"
    # Other work on the machine changes every number here: say how busy it was.
    echo "load average (1, 5, 15 min): before $load_before, after $(cut -d' ' -f1-3 /proc/loadavg)"
} | tee "$results/side-by-side.txt"
