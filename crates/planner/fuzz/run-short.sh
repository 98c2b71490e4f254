#!/usr/bin/env bash
# Short fuzzing run of every planner fuzz target (the file parsers), for the test suite:
#
#   bash crates/planner/fuzz/run-short.sh [seconds-per-target]
#
# The runner is canopen's (crates/canopen/fuzz/run-short.sh): one script for both projects.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
FUZZ_PROJECT="$here" exec bash "$here/../../canopen/fuzz/run-short.sh" "$@"
