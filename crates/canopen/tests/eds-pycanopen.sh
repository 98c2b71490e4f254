#!/usr/bin/env bash
# The EDS cross-check against a peer tool: the Python `canopen` package (PyPI) loads the CiA 306
# EDS this crate writes for a CiA 402 joint drive (example `drive_eds`), and
# eds_pycanopen.py checks what it understood (types, access, defaults, $NODEID, arrays).
#
#   crates/canopen/tests/eds-pycanopen.sh
#
# Needs python3 with venv and PyPI; the venv is tests/interop/venv.sh's (under
# $CARGO_TARGET_DIR or target/, python-canopen and python-can at pinned versions), made once
# and reused. Exits non-zero when the tool cannot be installed, the EDS cannot be written, or
# any check fails.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/../../.." && pwd)"
target="${CARGO_TARGET_DIR:-$repo/target}"
out="$target/pycanopen-eds"
python=$(bash "$repo/tests/interop/venv.sh")

mkdir -p "$out"
(cd "$repo" && cargo run --quiet -p canopen --example drive_eds) >"$out/drive.eds"
if [[ ! -s "$out/drive.eds" ]]; then
    echo "eds-pycanopen: the drive_eds example wrote nothing" >&2
    exit 1
fi
"$python" "$here/eds_pycanopen.py" "$out/drive.eds"
