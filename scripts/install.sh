#!/usr/bin/env bash
# Install starcrash on Debian 12 (or a Debian-like system): the system packages
# it needs (compilers, Open MPI, FFTW3), a virtual environment
# .venv in the repository root, and the package itself (`pip install .[test]`),
# which builds the f2py module starcrash._core and the MPI executable
# starcrash.x (.venv/bin/starcrash.x).
#
# Idempotent: apt is skipped when every package is already installed, an
# existing working .venv is reused, pip reuses what is already installed.
# Works from any directory. Environment knobs:
#   STARCRASH_VENV=path             the venv to use (default: <repo>/.venv)
#   STARCRASH_MPI4PY_FROM_SOURCE=1  build mpi4py from source with mpicc instead
#                                   of the PyPI wheel (about 3 minutes on 2 cores)
#   STARCRASH_CPU=native            build the core for this CPU (meson option cpu,
#                                   default x86-64-v2: runs on any x86-64; native is
#                                   4-6% faster with AVX2 and gives the same bits)
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
VENV="${STARCRASH_VENV:-$ROOT/.venv}"
start=$SECONDS

say() { printf '==> %s\n' "$*"; }
die() { printf 'install.sh: error: %s\n' "$*" >&2; exit 1; }

# ---------------------------------------------------------------------------
# 1. System packages.
# gcc compiles the f2py C wrapper (gfortran pulls it in anyway).
pkgs=(gfortran gcc libopenmpi-dev openmpi-bin libfftw3-dev pkg-config)

python_ok() {
  # A python3 that can build extensions (Python.h) and make venvs (ensurepip).
  command -v python3 > /dev/null 2>&1 && python3 - << 'EOF' > /dev/null 2>&1
import ensurepip, os, sys, sysconfig, venv
assert sys.version_info >= (3, 11)
assert os.path.exists(os.path.join(sysconfig.get_paths()["include"], "Python.h"))
EOF
}
if ! python_ok; then
  pkgs+=(python3 python3-venv python3-dev)
fi

missing=()
for p in "${pkgs[@]}"; do
  if [[ "$(dpkg-query -W -f='${Status}' "$p" 2> /dev/null || true)" != "install ok installed" ]]; then
    missing+=("$p")
  fi
done

if ((${#missing[@]})); then
  command -v apt-get > /dev/null 2>&1 || die "missing packages ${missing[*]} and no apt-get; install them by hand"
  SUDO=()
  if [[ $(id -u) -ne 0 ]]; then
    command -v sudo > /dev/null 2>&1 || die "missing packages ${missing[*]}; run as root or install sudo"
    SUDO=(sudo)
  fi
  say "apt-get update"
  "${SUDO[@]}" env DEBIAN_FRONTEND=noninteractive apt-get update -q
  say "apt-get install ${missing[*]}"
  "${SUDO[@]}" env DEBIAN_FRONTEND=noninteractive apt-get install -y -q "${missing[@]}"
else
  say "system packages already installed (${pkgs[*]}): skipping apt"
fi
python_ok || die "python3 ($(command -v python3 || echo none)) cannot build extensions or create venvs"

# ---------------------------------------------------------------------------
# 2. Virtual environment.
if [[ -x "$VENV/bin/python" ]] && "$VENV/bin/python" -c 'import sys' > /dev/null 2>&1; then
  say "reusing virtual environment $VENV ($("$VENV/bin/python" --version))"
else
  say "creating virtual environment $VENV with $(command -v python3) ($(python3 --version))"
  rm -rf "$VENV"
  python3 -m venv "$VENV"
fi
PY="$VENV/bin/python"
# meson-python looks meson and ninja up on PATH: use the venv's.
export PATH="$VENV/bin:$PATH"
PIP=("$PY" -m pip --disable-pip-version-check)

say "upgrading pip"
"${PIP[@]}" install -q --upgrade pip

# ---------------------------------------------------------------------------
# 3. The package.  The build requirements (from pyproject.toml) go into the
# venv and the build runs without isolation: faster on re-runs, and the numpy
# the extension is compiled against is the numpy it runs with.
mapfile -t build_reqs < <("$PY" - << 'EOF'
import tomllib
with open("pyproject.toml", "rb") as f:
    print("\n".join(tomllib.load(f)["build-system"]["requires"]))
EOF
)
say "installing build requirements: ${build_reqs[*]}"
"${PIP[@]}" install -q "${build_reqs[@]}"

# mpi4py: the PyPI wheel carries no MPI of its own; it loads the system
# libmpi.so.40 (Open MPI) at run time, the library starcrash._core is linked
# with (checked below).  STARCRASH_MPI4PY_FROM_SOURCE=1 compiles it with mpicc.
if [[ "${STARCRASH_MPI4PY_FROM_SOURCE:-0}" == 1 ]]; then
  if ! "$PY" -c 'import mpi4py' > /dev/null 2>&1 \
      || compgen -G "$("$PY" -c 'import mpi4py, os; print(os.path.dirname(mpi4py.__file__))')/MPI.openmpi.*.so" > /dev/null; then
    say "building mpi4py from source against $(command -v mpicc) (a few minutes)"
    MPICC="$(command -v mpicc)" "${PIP[@]}" install -q --force-reinstall --no-deps --no-binary mpi4py mpi4py
  else
    say "mpi4py already built from source"
  fi
fi

say "pip install .[test] (meson: Fortran core, f2py module starcrash._core, starcrash.x)"
t0=$SECONDS
"${PIP[@]}" install --progress-bar off --no-build-isolation \
  ${STARCRASH_CPU:+-Csetup-args=-Dcpu=$STARCRASH_CPU} ".[test]"
say "package built and installed in $((SECONDS - t0)) s"

# ---------------------------------------------------------------------------
# 4. Check: the extension imports, starcrash.x is on the venv's PATH, and
# mpi4py and the extension share one libmpi (else comm.py2f() handles would be
# meaningless to the Fortran core).
[[ -x "$VENV/bin/starcrash.x" ]] || die "$VENV/bin/starcrash.x was not installed"
"$PY" - << 'EOF' || die "post-install check failed (see above)"
from mpi4py import MPI
from starcrash import _core  # noqa: F401

with open("/proc/self/maps") as f:
    libs = sorted({line.split()[-1] for line in f if "/libmpi.so" in line})
print(f"    mpi4py {MPI.Get_library_version().splitlines()[0].strip()}")
print(f"    libmpi loaded: {' '.join(libs)}")
if len(libs) != 1:
    raise SystemExit(f"mpi4py and starcrash._core load different MPI libraries: {libs}")
EOF
say "done in $((SECONDS - start)) s. Use: source $VENV/bin/activate; mpirun -n 2 starcrash.x"
