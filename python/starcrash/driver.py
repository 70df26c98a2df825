"""Drive the compiled StarCrash core from Python.

`run(directory)` does what ``starcrash.x`` does in a run folder: it reads and
validates ``sph.input`` and ``sph.init`` (or the ``restart.sph`` to continue),
hands the parameters to the Fortran core (``starcrash._core``), runs the
iteration loop one MAINIT at a time (so that Python can report progress) and
returns a summary of the run. The MPI communicator comes from mpi4py.

Units are StarCrash code units (G = 1; AMNS and RNS set mass and length).
"""

from __future__ import annotations

import math
import os
import time
from contextlib import contextmanager
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from . import inputs
from . import io as scio

#: Setups the compiled core can build (the others stop with a clear message).
BUILT_INAMES: tuple[str, ...] = ("1es", "1em")


class RunError(RuntimeError):
    """The core refused to start or stopped with an error (one-line message)."""


@dataclass
class RunSummary:
    """What a finished run reports (code units)."""

    directory: Path
    npart: int
    nit: int
    t: float
    epot: float
    ekin: float
    eint: float
    etot: float
    virial: float
    gam: float
    amns: float
    rns: float
    energy_drift: float | None = None
    energy_drift_max: float | None = None
    dynamical_span: tuple[float, float] | None = None
    wall_seconds: float = 0.0
    files: list[str] = field(default_factory=list)

    @property
    def virial_ratio(self) -> float:
        """(3(Gamma-1)U + W + 2T)/|W|: 0 in virial equilibrium."""
        return self.virial / abs(self.epot) if self.epot else float("nan")

    def analytic_polytrope(self) -> tuple[float, float]:
        """W and U of the Lane-Emden polytrope n = 1/(Gamma-1) with mass AMNS and radius RNS."""
        n = 1.0 / (self.gam - 1.0)
        w = -3.0 / (5.0 - n) * self.amns**2 / self.rns
        return w, -w / (3.0 * (self.gam - 1.0))

    def format(self) -> str:
        """A short human-readable report."""
        w_an, u_an = self.analytic_polytrope()
        lines = [
            f"starcrash run finished in {self.directory}",
            f"  particles          N = {self.npart}",
            f"  iterations         {self.nit}, t = {self.t:.4f} (wall {self.wall_seconds:.1f} s)",
            f"  potential energy   W = {self.epot:.6f}   (polytrope n={1/(self.gam-1):.3g}: {w_an:.6f},"
            f" {100*(self.epot-w_an)/abs(w_an):+.3f}%)",
            f"  internal energy    U = {self.eint:.6f}   (polytrope: {u_an:.6f},"
            f" {100*(self.eint-u_an)/abs(u_an):+.3f}%)",
            f"  kinetic energy     T = {self.ekin:.3e}",
            f"  total energy       E = {self.etot:.6f}",
            f"  virial ratio       (3(G-1)U + W + 2T)/|W| = {self.virial_ratio:.2e}",
        ]
        if self.energy_drift is not None and self.dynamical_span is not None:
            t0, t1 = self.dynamical_span
            lines.append(
                f"  energy drift       {self.energy_drift:.2e} (E(end)-E(start))/|E|, max deviation"
                f" {self.energy_drift_max:.2e}, dynamical phase t = {t0:.3f} .. {t1:.3f}"
            )
        else:
            lines.append("  energy drift       (no dynamical phase in this run)")
        lines.append(f"  files              {', '.join(self.files)}")
        return "\n".join(lines)


@contextmanager
def _in_directory(path: Path) -> Iterator[None]:
    old = Path.cwd()
    os.chdir(path)
    try:
        yield
    finally:
        os.chdir(old)


def _core_arguments(run: inputs.RunInput, quiet: bool) -> dict[str, float | int]:
    """Keyword arguments of ``_core.sc_set_input`` from a validated RunInput."""
    args: dict[str, float | int] = {}
    for f in fields(run):
        args[f.name] = getattr(run, f.name)
    args["quiet"] = 1 if quiet else 0
    return args


def prepare(directory: str | os.PathLike[str]) -> tuple[inputs.RunInput, str, bool]:
    """Read and validate the run folder before any work starts.

    Returns the parameters, the INAME ('' for a restart) and whether this is a
    restart. Raises `inputs.InputError` or `scio.DumpError` with a one-line message.
    """
    d = Path(directory)
    if not d.is_dir():
        raise inputs.InputError(f"{d}: not a directory")
    run = inputs.read_input(d / "sph.input")
    restart_path = d / "restart.sph"
    restart = restart_path.exists()
    if restart:
        scio.read_dump(restart_path)  # validates the whole file before the core reads it
        iname = ""
    else:
        iname = inputs.read_init(d / "sph.init")
    inputs.validate(run, "sph.input", need_polytrope=not restart)
    if not restart and iname not in BUILT_INAMES:
        if iname in inputs.KNOWN_INAMES:
            raise inputs.InputError(
                f"sph.init: INAME='{iname}' is a StarCrash setup not yet available in this build"
                f" (available: {', '.join(BUILT_INAMES)})"
            )
        raise inputs.InputError(
            f"sph.init: unknown INAME '{iname}' (known: {', '.join(inputs.KNOWN_INAMES)})"
        )
    return run, iname, restart


def run(
    directory: str | os.PathLike[str],
    comm: object | None = None,
    *,
    quiet: bool = True,
    progress: Callable[[int, float, float, float], None] | None = None,
    progress_every: int = 10,
) -> RunSummary:
    """Run the StarCrash calculation in `directory` and return its summary.

    comm: an mpi4py communicator (default MPI.COMM_WORLD). quiet: silence the
    legacy per-iteration log of the core. progress(nit, t, dt, tf) is called
    every `progress_every` iterations on rank 0.
    """
    from mpi4py import MPI

    from . import _core

    d = Path(directory).resolve()
    run_input, iname, restart = prepare(d)
    mpicomm = comm if comm is not None else MPI.COMM_WORLD
    start = time.perf_counter()
    with _in_directory(d):
        _core.sc_set_input(**_core_arguments(run_input, quiet))
        ierr, msg = _core.sc_check_input("sph.input", 0 if restart else 1)
        if ierr != 0:
            raise inputs.InputError(_text(msg))
        ierr, msg = _core.sc_start(mpicomm.py2f(), iname or "   ", "restart.sph" if restart else "")
        if ierr != 0:
            raise RunError(_text(msg))
        done = 0
        while not done:
            done, t, dt, nit = _core.sc_step()
            if progress is not None and mpicomm.Get_rank() == 0 and (done or nit % progress_every == 0):
                progress(nit, t, dt, run_input.tf)
        epot, ekin, eint, etot, vir = _core.sc_energies()
        npart, _ = _core.sc_npart()
        _core.sc_finish()
    summary = RunSummary(
        directory=d, npart=int(npart), nit=int(nit), t=float(t), epot=float(epot), ekin=float(ekin),
        eint=float(eint), etot=float(etot), virial=float(vir), gam=run_input.gam,
        amns=run_input.amns, rns=run_input.rns, wall_seconds=time.perf_counter() - start,
    )
    _add_history(summary, run_input)
    return summary


def _text(msg: bytes | str) -> str:
    if isinstance(msg, bytes):
        msg = msg.decode(errors="replace")
    return str(msg).strip()


def energy_drift(t: np.ndarray, etot: np.ndarray, t_start: float) -> tuple[float, float, tuple[float, float]] | None:
    """Relative change of E after `t_start`: (end - start)/|start| and the max |E - E_start|/|E_start|."""
    sel = t >= t_start
    if np.count_nonzero(sel) < 2:
        return None
    e = etot[sel]
    e0 = e[0]
    return float((e[-1] - e0) / abs(e0)), float(np.max(np.abs(e - e0)) / abs(e0)), (float(t[sel][0]), float(t[sel][-1]))


def _add_history(summary: RunSummary, run_input: inputs.RunInput) -> None:
    d = summary.directory
    energy = d / "energy.sph"
    if energy.exists():
        hist = scio.read_energy(energy)
        t_dyn = run_input.treloff if run_input.nrelax > 0 else -math.inf
        res = energy_drift(np.asarray(hist["t"]), np.asarray(hist["etot"]), t_dyn)
        if res is not None and t_dyn < summary.t:
            summary.energy_drift, summary.energy_drift_max, summary.dynamical_span = res
    summary.files = sorted(p.name for p in d.iterdir() if p.suffix == ".sph" and p.name != "sph.input")
