"""Shared helpers for tests that drive the compiled core directly (``starcrash._core``)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]

#: Parameters of the reference 1es run (../shared/reference/1es/sph.input), plus the run-time sizes.
DEFAULTS: dict[str, float | int] = dict(
    tf=10.0, dtout=1.0, gam=2.0, n=16000, nnopt=48, nav=0, alpha=0.0, beta=0.0, eta2=0.0, ngr=1,
    xgrmin=-1.5, xgrmax=1.5, ygrmin=-1.5, ygrmax=1.5, zgrmin=-1.5, zgrmax=1.5,
    xgrlim=1.5, ygrlim=1.5, zgrlim=1.5, hmin=-1.0, hmax=1.0, nrelax=1, trelax=1.0, sep0=0.0,
    qdar=1.0, amns=1.0, rns=1.0, rp=0.0, vpeak=0.0, treloff=100.0, ngravrad=0, sol=1000.0,
    ngrav=64, nnmax=200, nitch=25, dumpbytes=4, gravself=1, checkmin=0.0, ndensplot=0, nkernel=0,
    ngradh=0, cn=0.6, neos=0, nintvar=1, meanmu=0.62, munit=1.9891e33, runit=6.9599e10,
    profilefile="", stellarevolutioncodetype=1, densityexponent=0.5, mco=0.0, hco=0.0, e0=-1.0,
    particleorder=1,
    quiet=1,
)


def core():
    """The compiled extension, imported lazily so collection works without it."""
    from starcrash import _core

    return _core


def set_input(**overrides: float | int) -> None:
    """sc_set_input with the reference 1es values, overridden by keyword."""
    args = dict(DEFAULTS)
    args.update(overrides)
    core().sc_set_input(**args)


def comm_handle() -> int:
    from mpi4py import MPI

    return MPI.COMM_WORLD.py2f()


def load_particles(x, y, z, m, h, a, v=None) -> None:
    n = len(x)
    vx = vy = vz = np.zeros(n)
    if v is not None:
        vx, vy, vz = v
    core().sc_load_particles(comm_handle(), x, y, z, vx, vy, vz, m, h, a)


def mpi_env() -> dict[str, str]:
    env = dict(os.environ)
    env.update(OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1")
    # one thread per rank unless a test asks for more (tests/test_threads.py)
    env.pop("OMP_NUM_THREADS", None)
    return env


def starcrash_exe() -> str:
    """Path of starcrash.x (installed beside the Python interpreter)."""
    exe = Path(sys.executable).parent / "starcrash.x"
    if exe.exists():
        return str(exe)
    found = shutil.which("starcrash.x")
    if not found:
        raise FileNotFoundError("starcrash.x not found on PATH")
    return found


def run_exe(rundir: Path, nranks: int = 1,
            timeout: float = 900) -> subprocess.CompletedProcess[str]:
    """Run starcrash.x in `rundir` under mpirun with `nranks` ranks."""
    cmd = ["mpirun", "-n", str(nranks), starcrash_exe()]
    return subprocess.run(cmd, cwd=rundir, env=mpi_env(), capture_output=True, text=True,
                          timeout=timeout)


def run_cli(args: list[str], cwd: Path | None = None, nranks: int = 0,
            timeout: float = 900) -> subprocess.CompletedProcess[str]:
    """Run the `starcrash` command (under mpirun when nranks > 0)."""
    cmd = [sys.executable, "-m", "starcrash.cli", *args]
    if nranks > 0:
        cmd = ["mpirun", "-n", str(nranks), *cmd]
    return subprocess.run(cmd, cwd=cwd, env=mpi_env(), capture_output=True, text=True,
                          timeout=timeout)


def write_input(path: Path, **overrides: float | int) -> None:
    """Write a legacy sph.input with the DEFAULTS (minus the Python-only 'quiet'), overridden."""
    vals = {k: v for k, v in DEFAULTS.items() if k != "quiet"}
    vals.update(overrides)
    lines = [" &INPUT"]
    for k, v in vals.items():
        lines.append(f" {k.upper()}= {v!r} ,")
    lines.append(" &END")
    path.write_text("\n".join(lines) + "\n")


def write_init(path: Path, iname: str) -> None:
    path.write_text(f" &INITT\n INAME='{iname}'\n &END\n")
