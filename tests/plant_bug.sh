#!/usr/bin/env bash
# The planted-bug experiment of tests/PLANTED_BUGS.md: apply one sed expression to one
# source file, rebuild (scripts/dev-build.sh), run the fast unit tests of the SPH sums and gravity,
# print which fail, and restore the file (git checkout) and the build.
#   bash tests/plant_bug.sh fortran/forces.f90 '224s/cij = (/cij = 1.02_dp * (/'
set -euo pipefail
cd "$(dirname "$0")/.."
file=$1 expr=$2
git diff --quiet -- "$file" || { echo "plant_bug.sh: $file has uncommitted changes" >&2; exit 1; }
restore() { git checkout -q -- "$file"; bash scripts/dev-build.sh > /dev/null; }
trap restore EXIT
sed -i "$expr" "$file"
git diff --quiet -- "$file" && { echo "plant_bug.sh: the expression changed nothing" >&2; exit 1; }
git diff -U0 -- "$file" | grep '^[-+] '
bash scripts/dev-build.sh > /dev/null
.venv/bin/python -m pytest -q -p no:cacheprovider tests/test_sph_sums.py tests/test_kernel.py tests/test_gradh.py \
  tests/test_neighbours_hydro.py tests/test_gravity_short.py | grep -E '^FAILED|passed|failed' || true
