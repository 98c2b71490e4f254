#!/usr/bin/env bash
# Builds cargo test binaries on the host and runs them all where vcan exists (run.sh: the host
# if its kernel has CAN, else one QEMU guest boot), so nothing compiles inside the slow guest.
#
#   tests/vcan/run-tests.sh [--timeout SECS] CARGO_TEST_ARGS... [-- TEST_BINARY_ARGS...]
#   e.g. tests/vcan/run-tests.sh -p canopen --features vcan --test vcan -- --test-threads=1
#
# CARGO_TEST_ARGS go to `cargo test --no-run` (package, features, targets, profile); the
# TEST_BINARY_ARGS go to every test binary. Fails if the build fails, if no test binary was
# built, or if any binary fails.
# The whole script is one { ... } block: bash parses it completely before running any of it,
# so editing or updating this file while a run is going on cannot derail that run.
{
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd -P)

die() {
    printf 'vcan: error: %s\n' "$*" >&2
    exit 1
}

run_args=()
cargo_args=()
test_args=()
while (($#)); do
    case $1 in
    --timeout)
        (($# >= 2)) || die "--timeout needs a value"
        run_args+=(--timeout "$2")
        shift 2
        ;;
    --timeout=*)
        run_args+=("$1")
        shift
        ;;
    -h | --help)
        sed -n '2,10s/^# \{0,1\}//p' "${BASH_SOURCE[0]}"
        exit 0
        ;;
    --)
        shift
        test_args=("$@")
        break
        ;;
    *)
        cargo_args+=("$1")
        shift
        ;;
    esac
done

json=$(mktemp "${TMPDIR:-/tmp}/marcha-vcan-cargo.XXXXXX")
trap 'rm -f -- "$json"' EXIT

printf 'vcan: building test binaries on the host: cargo test --no-run %s\n' "${cargo_args[*]}" >&2
cargo test --no-run --message-format=json-render-diagnostics "${cargo_args[@]}" >"$json" ||
    die "cargo test --no-run ${cargo_args[*]} failed"

# One JSON object per line; test executables are compiler-artifact messages whose profile has
# "test":true and whose "executable" is a path (not null).
pairs=()
declare -A seen=()
while IFS= read -r line; do
    [[ $line == *'"reason":"compiler-artifact"'* ]] || continue
    [[ $line =~ \"profile\":\{[^}]*\"test\":true ]] || continue
    [[ $line == *'"executable":"'* ]] || continue
    [[ $line =~ \"executable\":\"([^\"\\]*)\" ]] || die "cannot read the executable path in: $line"
    exe=${BASH_REMATCH[1]}
    [[ $line =~ \"manifest_path\":\"([^\"\\]*)\" ]] || die "cannot read the manifest path in: $line"
    dir=$(dirname "${BASH_REMATCH[1]}")
    [[ -z ${seen[$exe]:-} ]] || continue
    seen[$exe]=1
    [[ -x $exe ]] || die "cargo named $exe, which is not an executable file"
    pairs+=("$dir" "$exe")
done <"$json"

((${#pairs[@]})) || die "cargo test --no-run ${cargo_args[*]} built no test binary: nothing to run"
printf 'vcan: %d test binaries to run\n' "$((${#pairs[@]} / 2))" >&2
rm -f -- "$json"
trap - EXIT

exec "$here/run.sh" "${run_args[@]}" -- \
    bash "$here/run-each.sh" "${#test_args[@]}" "${test_args[@]}" "${pairs[@]}"
}
