#!/usr/bin/env bash
# Short fuzzing run of every canopen fuzz target (default 20 s each), for the test suite:
#
#   bash crates/canopen/fuzz/run-short.sh [seconds-per-target]
#
# Needs the nightly toolchain (`rustup toolchain install nightly`); installs cargo-fuzz from
# crates.io when missing. Exits non-zero when a target crashes (libFuzzer keeps the input
# under fuzz/artifacts/<target>/).
#
# Another cargo-fuzz project reuses it by naming its folder in FUZZ_PROJECT
# (crates/planner/fuzz/run-short.sh does).
set -euo pipefail
cd "${FUZZ_PROJECT:-$(dirname "$0")}"
secs="${1:-20}"

if ! cargo +nightly fuzz --version >/dev/null 2>&1; then
    echo "== installing cargo-fuzz"
    cargo install cargo-fuzz --locked
fi

# Keep fuzz builds out of the workspace's target dir (different flags would rebuild it).
export CARGO_TARGET_DIR="${CARGO_FUZZ_TARGET_DIR:-$PWD/target}"

mkdir -p logs
for target in $(cargo +nightly fuzz list); do
    echo "== fuzzing $target for ${secs}s"
    mkdir -p "corpus/$target"
    log="logs/$target.log"
    if ! cargo +nightly fuzz run "$target" "corpus/$target" -- \
        -max_total_time="$secs" -max_len=1024 -print_final_stats=1 >"$log" 2>&1; then
        tail -n 60 "$log" >&2
        echo "== $target FAILED: see $PWD/$log and artifacts/$target/" >&2
        exit 1
    fi
    grep -E '^(Done|stat::number_of_executed_units|#[0-9]+ *DONE)' "$log" || tail -n 3 "$log"
done
echo "== all fuzz targets ran ${secs}s without a crash"
