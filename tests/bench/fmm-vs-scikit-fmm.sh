#!/usr/bin/env bash
# Side-by-side benchmark of `marcha solve` (the fmm crate) against scikit-fmm, on the grids
# of issue 3: 2-D 500x500 and 2000x2000 with speed 1 and the smooth field
# F = 0.1 + 0.9 |sin(7 pi x) sin(5 pi y) + 0.3|, and 3-D 200^3 with speed 1, source at the
# centre; and those of issue 20: a 2000x2000 maze, and the learned W of fig10.toml and
# box3d.toml at fine cells (2000x2000, 200^3, made by `marcha learn`), source at the goal.
# Prints medians of several runs, the ratio and our peak memory per cell.
#
# Usage: tests/bench/fmm-vs-scikit-fmm.sh [--runs N] [--quick] [--no-skfmm] [--only TEXT]
#   --quick     only the 500x500 grids (a smoke test of the script itself)
#   --no-skfmm  our solver only (no virtual environment needed)
#   --only TEXT only the grids whose name contains TEXT (`learned`, `maze`, `200^3`)
# Environment: CARGO_TARGET_DIR (where the release binary is built, default target/).
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
venv="$root/tests/.venv-bench"
target="${CARGO_TARGET_DIR:-$root/target}"

use_skfmm=1
for arg in "$@"; do
    [[ "$arg" == "--no-skfmm" ]] && use_skfmm=0
done

echo "building marcha (release) in $target" >&2
(cd "$root" && CARGO_TARGET_DIR="$target" cargo build --release -q -p marcha)
marcha="$target/release/marcha"

if [[ ! -x "$venv/bin/python" ]]; then
    echo "creating $venv" >&2
    python3 -m venv "$venv"
fi
if [[ $use_skfmm == 1 ]]; then
    "$venv/bin/python" -c "import numpy, skfmm" 2>/dev/null \
        || "$venv/bin/pip" install -q numpy scikit-fmm
else
    "$venv/bin/python" -c "import numpy" 2>/dev/null || "$venv/bin/pip" install -q numpy
fi

# The machine sets OPENBLAS_CORETYPE for old OpenBLAS builds; neither solver uses BLAS, but
# keep numpy on its own kernels for a fair run.
env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE \
    "$venv/bin/python" "$here/fmm_bench.py" --marcha "$marcha" "$@"
