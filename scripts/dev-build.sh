#!/usr/bin/env bash
# Fast rebuild during development: recompile what changed and reinstall
# starcrash into .venv (made by scripts/install.sh).
#
# A plain (non-editable) install from a persistent meson build directory,
# build/dev: ninja recompiles only the changed Fortran files (and what uses
# their modules), then pip re-installs the small wheel.  Not an editable
# install on purpose: meson-python's editable mode rebuilds on *import*, and
# under `mpirun -n 2` both ranks would run ninja in the same build directory at
# once.  Extra arguments go to pip (e.g. -v to see the compiler commands).
# If build/dev gets confused (new Python, moved venv): rm -rf build/dev.
# STARCRASH_CPU=native (or x86-64-v3): the meson option cpu of that build (keep one
# build directory per value: STARCRASH_BUILD_DIR=build/native).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
VENV="${STARCRASH_VENV:-$PWD/.venv}"
[[ -x "$VENV/bin/python" ]] || { echo "dev-build.sh: no $VENV; run scripts/install.sh first" >&2; exit 1; }
# meson-python looks meson and ninja up on PATH: use the venv's.
export PATH="$VENV/bin:$PATH"
t0=$EPOCHREALTIME
"$VENV/bin/python" -m pip install --disable-pip-version-check --progress-bar off -q \
  --no-build-isolation --no-deps -Cbuild-dir="${STARCRASH_BUILD_DIR:-build/dev}" \
  ${STARCRASH_CPU:+-Csetup-args=-Dcpu=$STARCRASH_CPU} "$@" .
awk -v a="$t0" -v b="$EPOCHREALTIME" -v v="$VENV" \
  'BEGIN { printf "==> starcrash rebuilt and installed into %s in %.1f s\n", v, b - a }'
