#!/usr/bin/env bash
# Makes (once) the Python venv the peer-tool checks use: python-canopen and python-can from
# PyPI at pinned versions, under $CARGO_TARGET_DIR (or target/) as interop-venv/, and prints
# its python. Built with Debian's /usr/bin/python3 where there is one: the interop tests run
# it inside the QEMU vcan guest too (which sees the host's files), and a version manager's
# shim there costs tens of seconds per start (tests/vcan/README.md).
#
#   tests/interop/venv.sh        # prints e.g. /work/target/interop-venv/bin/python
#
# Needs python3 with venv and PyPI the first time; exits non-zero when the install fails.
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
target="${CARGO_TARGET_DIR:-$repo/target}"
venv="$target/interop-venv"
# The versions the interop tests were written against (issue 21); bump both together.
pins=(canopen==2.4.1 python-can==4.6.1)
base=/usr/bin/python3
[[ -x $base ]] || base=$(command -v python3)

stamp="$venv/.pins"
if [[ ! -x $venv/bin/python || ! -f $stamp || $(<"$stamp") != "${pins[*]}" ]]; then
    rm -rf -- "$venv"
    "$base" -m venv "$venv" >&2
    "$venv/bin/pip" install --quiet --disable-pip-version-check "${pins[@]}" >&2
    printf '%s' "${pins[*]}" >"$stamp"
fi
"$venv/bin/python" -c 'import canopen, can' >&2
printf '%s\n' "$venv/bin/python"
