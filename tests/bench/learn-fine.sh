#!/usr/bin/env bash
# `marcha learn --no-maps` on the shipped tasks at fine cells (issue 20): fig10 at 2000^2,
# box3d at 200^3 with the paper's learner and the default (flow) one. Wall and CPU time and
# peak memory of the whole process, on one thread and on every core, medians; with
# --baseline, another marcha build interleaved with ours (e.g. the last release's).
#
# Usage: tests/bench/learn-fine.sh [--runs N] [--only TEXT] [--baseline PATH/TO/marcha]
# Environment: CARGO_TARGET_DIR (where the release binary is built, default target/).
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
target="${CARGO_TARGET_DIR:-$root/target}"

echo "building marcha (release) in $target" >&2
(cd "$root" && CARGO_TARGET_DIR="$target" cargo build --release -q -p marcha)
python3 "$here/learn_bench.py" --marcha "$target/release/marcha" "$@"
