"""Drive the compiled StarCrash core from Python.

`run(directory)` does what ``starcrash.x`` does in a run folder: it reads and
validates ``sph.input`` and ``sph.init`` (or the ``restart.sph`` to continue),
hands the parameters to the Fortran core (``starcrash._core``), runs the
iteration loop one MAINIT at a time (so that Python can report progress) and
returns a summary of the run. The MPI communicator comes from mpi4py.

* Validation before any work (:func:`prepare`): the namelists, INAME, a restart
  dump, the files the setup reads (pos.sph, pos2.sph, axes1.sph, axes2.sph), NNOPT
  against NNMAX and the star's particle count, and (NGR = 1) a gravity box that
  covers the stars. Every refusal is one line naming the file and the field.
* Progress (:class:`Progress`, every ``progress_every`` iterations on rank 0):
  iteration, t / TF, dt, the energy drift since the dynamical phase began, the
  particles off the gravity grid (NPOUT), wall time and an estimate of the time left.
* One run per folder (:mod:`starcrash.runlock`): after validation and before anything is
  written, rank 0 takes ``starcrash.lock`` with the protocol of ``starcrash.x``; a folder in
  use by another run (either entry point) is refused with :class:`RunError`, one line.
* Stopping (Ctrl-C, SIGTERM, SIGUSR1): the signal only sets a flag; after the
  current iteration the ranks agree on it (an all-reduce every iteration), the state
  is written to restart.sph (atomically, rank 0), the core is closed and
  :class:`RunInterrupted` is raised. A second signal interrupts at once.
* HDF5 (``hdf5=True``): a GADGET-layout snapshot_NNN.hdf5 beside every outNNN.sph
  as soon as the dump appears (rank 0, :mod:`starcrash.hdf5`).
* Timing (``timing=True``, as ``starcrash run`` does): the core prints its table of wall
  seconds by phase (NENE, RHOS, VDOTS hydro, QGRAV, I/O, comm, other) after each
  outNNN.sph and at the end; :func:`timings` returns the same numbers as a dict and
  :attr:`RunSummary.timings` holds them for the finished run.

Units are StarCrash code units (G = 1; AMNS and RNS set mass and length).
"""

from __future__ import annotations

import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from . import inputs, runlock, variables
from . import io as scio

#: Setups the compiled core can build (the others stop with a clear message).
BUILT_INAMES: tuple[str, ...] = inputs.BUILT_INAMES

#: The phases of the core's timing table (module fortran/timing.f90), in the order of
#: ``_core.sc_timers``: NENE, RHOS, VDOTS hydro (and ADOTS), QGRAV (and radiation reaction),
#: I/O (dumps, history files, ENOUT), comm (the all-reduces), other (the rest of an
#: iteration), setup (INIT: the setup, the first NENE, LFSTART; not per iteration).
TIMER_PHASES: tuple[str, ...] = ("nene", "rhos", "hydro", "qgrav", "io", "comm", "other",
                                 "setup")

#: Signals that ask a run to stop cleanly after the current iteration. mpirun turns a
#: Ctrl-C into SIGTERM for the ranks (and SIGKILL a second later unless
#: ``--mca odls_base_sigkill_timeout`` is raised) and forwards SIGUSR1 unchanged.
STOP_SIGNALS: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1)


class RunError(RuntimeError):
    """The core refused to start or stopped with an error (one-line message)."""


class RunInterrupted(RuntimeError):
    """The run was stopped by a signal after writing restart.sph.

    ``nit``, ``t``: the iteration and time reached; ``restart``: the dump written;
    ``signum``: the signal; ``exit_code``: 128 + signum (130 for Ctrl-C).
    """

    def __init__(self, nit: int, t: float, restart: Path, signum: int) -> None:
        self.nit = nit
        self.t = t
        self.restart = restart
        self.signum = signum
        try:
            name = signal.Signals(signum).name
        except ValueError:
            name = f"signal {signum}"
        super().__init__(f"interrupted by {name} at iteration {nit}, t = {t:.6g}; state written to "
                         f"{restart} (run again to continue)")

    @property
    def exit_code(self) -> int:
        """The shell convention for 'ended by signal N': 128 + N."""
        return 128 + self.signum


@dataclass
class Progress:
    """One progress report (code units; times in seconds are wall-clock).

    ``energy_drift`` is (E - E0)/|E0| with E0 the total energy at the first iteration of the
    dynamical phase of this launch (None while the run still relaxes: the drag removes energy
    on purpose); ``npout`` the particles off the gravity grid at the last QGRAV (None when the
    core does not report it); ``eta`` the estimated wall time left (None before any progress).
    """

    nit: int
    t: float
    tf: float
    dt: float
    etot: float
    energy_drift: float | None
    relaxing: bool
    npout: int | None
    elapsed: float
    eta: float | None
    done: bool

    def format(self) -> str:
        """A one-line human-readable report."""
        frac = 100.0 * self.t / self.tf if self.tf > 0 else float("nan")
        drift = "relaxing" if self.relaxing else (
            "dE/E      n/a" if self.energy_drift is None else f"dE/E {self.energy_drift:+.2e}")
        grid = "" if self.npout is None else f"  off-grid {self.npout}"
        return (f"  it {self.nit:6d}  t = {self.t:9.4f} / {self.tf:g} ({frac:5.1f}%)  "
                f"dt = {self.dt:.3e}  {drift}{grid}  elapsed {_hms(self.elapsed)}  "
                f"ETA {'--' if self.eta is None else _hms(self.eta)}")


def _hms(seconds: float) -> str:
    s = max(0.0, float(seconds))
    if s < 60:
        return f"{s:.1f}s"
    if s < 3600:
        return f"{int(s // 60)}m{int(s % 60):02d}s"
    return f"{int(s // 3600)}h{int(s % 3600 // 60):02d}m"


@dataclass
class RunSummary:
    """What a finished run reports (code units).

    ``timings``: wall seconds by phase of this launch, mean over the ranks (see
    :func:`timings`); ``timed_iterations``: the iterations they cover. ``formulation``: the
    hydrodynamics, kernel and viscosity of the run in words
    (:func:`starcrash.variables.formulation`, the line starcrash.x prints with its parameters).
    ``ranks`` x ``threads``: the MPI ranks and the OpenMP threads of each (OMP_NUM_THREADS).
    """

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
    nleft: int | None = None
    timings: dict[str, float] = field(default_factory=dict)
    timed_iterations: int = 0
    formulation: str = ""
    ranks: int = 1
    threads: int = 1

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
        single = self.nleft is None or self.nleft == self.npart
        n = 1 / (self.gam - 1) if self.gam != 1 else float("inf")
        lines = [
            f"starcrash run finished in {self.directory}",
            f"  particles          N = {self.npart}"
            + ("" if single else f" (star 1: {self.nleft}, star 2: {self.npart - self.nleft})"),
            f"  iterations         {self.nit}, t = {self.t:.4f} (wall {self.wall_seconds:.1f} s)",
        ]
        if self.formulation:
            lines.append(f"  formulation        {self.formulation}")
        lines.append(f"  parallel           {parallel_text(self.ranks, self.threads)}")
        if single and n < 5:
            w_an, u_an = self.analytic_polytrope()
            lines += [
                f"  potential energy   W = {self.epot:.6f}   (polytrope n={n:.3g}: {w_an:.6f},"
                f" {100*(self.epot-w_an)/abs(w_an):+.3f}%)",
                f"  internal energy    U = {self.eint:.6f}   (polytrope: {u_an:.6f},"
                f" {100*(self.eint-u_an)/abs(u_an):+.3f}%)",
            ]
        else:
            lines += [f"  potential energy   W = {self.epot:.6f}",
                      f"  internal energy    U = {self.eint:.6f}"]
        lines += [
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
        lines.append(f"  files              {', '.join(_group_files(self.files))}")
        return "\n".join(lines)


def _group_files(names: list[str]) -> list[str]:
    """outNNN.sph and snapshot_NNN.hdf5 series shown as 'out000.sph .. out010.sph (11)'."""
    import re

    out: list[str] = []
    series: dict[str, list[str]] = {}
    for nm in names:
        m = re.fullmatch(r"(out|snapshot_)\d+\.(sph|hdf5)", nm)
        if m:
            series.setdefault(m.group(1) + m.group(2), []).append(nm)
        else:
            out.append(nm)
    for group in series.values():
        group.sort()
        out.append(group[0] if len(group) == 1 else f"{group[0]} .. {group[-1]} ({len(group)})")
    return out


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


# ---------------------------------------------------------------------------------------------
# Validation before the run
# ---------------------------------------------------------------------------------------------


def check_setup_files(d: Path, run: inputs.RunInput, iname: str) -> list[str]:
    """Check what a new run of setup ``iname`` reads and builds, before any work starts.

    * pos.sph (2cr, 2qr, 2i1, 2iq, hy1, hyq), pos2.sph (2qr, 2iq, hyq), axes1.sph (2i1, 2iq)
      and axes2.sph (2iq) exist and are readable;
    * NNOPT is below the particle count of a star;
    * for NGR = 1, the gravity box XGRMIN..ZGRMAX covers every star as the setup places it
      (RNS about the setup's centres, or the particles of pos.sph; spec §6.2, §9).

    Raises :class:`inputs.InputError` with one line naming the file and the field; returns
    warnings (one line each) that do not stop the run: NNOPT > NNMAX/2 for a lattice setup
    (its first neighbour lists hold about 2 NNOPT and hit the cap, spec §9.6).
    """
    from . import setup_dialog as sd

    if iname == "erg":
        return _check_profile_star(d, run)
    kind = sd.SETUPS[iname]
    warnings: list[str] = []
    pos = pos2 = None
    ax1 = ax2 = None
    if kind.needs_pos:
        pos = _read_pos_for_run(d / "pos.sph", iname)
    if kind.needs_pos2:
        pos2 = _read_pos_for_run(d / "pos2.sph", iname)
    for name in kind.axes_files:
        p = d / name
        if not p.exists():
            raise inputs.InputError(f"{name}: not found; INAME '{iname}' needs the axis ratios "
                                    f"of the star (three numbers, `starcrash init` writes it)")
        try:
            axes = sd.read_axes(p)
        except sd.SetupError as exc:
            raise inputs.InputError(str(exc)) from None
        if name == "axes1.sph":
            ax1 = axes
        else:
            ax2 = axes
    if pos is not None and pos2 is not None and iname in ("2qr", "2iq"):
        qfile = pos2.total_mass / pos.total_mass
        if abs(run.qdar - qfile) > 1e-3 * qfile:
            raise inputs.InputError(f"sph.input: QDAR={run.qdar!r} differs from the mass ratio "
                                    f"M2/M1={qfile:.6g} of pos2.sph and pos.sph")

    # particles per star against NNOPT
    if kind.method == "relaxed":
        counts = [p.n for p in (pos, pos2) if p is not None]
    else:
        n1, n2 = sd.expected_particles(kind, run)
        counts = [c for c in (n1, n2) if c > 0]
    nstar = min(counts)
    if run.nnopt >= nstar:
        raise inputs.InputError(f"sph.input: NNOPT={run.nnopt} must be below the {nstar} "
                                f"particles of a star (raise N or lower NNOPT)")
    if kind.method == "lattice" and run.nnopt > run.nnmax // 2:
        warnings.append(f"sph.input: NNOPT={run.nnopt} > NNMAX/2={run.nnmax // 2}: the lattice "
                        f"start has about 2 NNOPT neighbours and the first lists hit the NNMAX cap")

    # the gravity box
    if run.ngr == 1:
        try:
            boxes = sd.star_layout(kind, run, pos, pos2, ax1, ax2)
        except sd.SetupError as exc:
            raise inputs.InputError(f"sph.init: {exc}") from None
        lo = (run.xgrmin, run.ygrmin, run.zgrmin)
        hi = (run.xgrmax, run.ygrmax, run.zgrmax)
        for b in boxes:
            for ax, name in enumerate("XYZ"):
                if b.lo[ax] < lo[ax] or b.hi[ax] > hi[ax]:
                    raise inputs.InputError(
                        f"sph.input: the gravity box {name}GRMIN..{name}GRMAX = "
                        f"{lo[ax]:g}..{hi[ax]:g} does not cover {b.name} ({name.lower()} from "
                        f"{b.lo[ax]:.4g} to {b.hi[ax]:.4g}); widen the box or use NGR=2")
    return warnings


def _check_profile_star(d: Path, run: inputs.RunInput) -> list[str]:
    """INAME 'erg': PROFILEFILE named and a readable MESA profile (the checks and messages of
    the core's reader, module mesa_profile), NNOPT below N, and the star inside the NGR = 1 box
    (the words of setups_profile)."""
    from . import mesa

    if not run.profilefile.strip():
        raise inputs.InputError("sph.input: PROFILEFILE must name the stellar profile for "
                                "INAME='erg'")
    try:
        prof = mesa.read_mesa_profile(d / run.profilefile.strip())
    except mesa.MesaProfileError as exc:
        raise inputs.InputError(str(exc)) from None
    if run.nnopt >= run.n:
        raise inputs.InputError(f"sph.input: NNOPT={run.nnopt} must be below the {run.n} "
                                f"particles of a star (raise N or lower NNOPT)")
    radius = prof.star_radius_cm / run.runit
    half = min(-run.xgrmin, run.xgrmax, -run.ygrmin, run.ygrmax, -run.zgrmin, run.zgrmax)
    if run.ngr == 1 and radius > half:
        raise inputs.InputError(f"sph.input: the star of PROFILEFILE={run.profilefile.strip()} "
                                f"(radius {radius!r} in RUNIT) does not fit the NGR=1 gravity "
                                f"box XGRMIN..ZGRMAX")
    return []


def _read_pos_for_run(p: Path, iname: str) -> scio.Pos:
    if not p.exists():
        raise inputs.InputError(f"{p.name}: not found; INAME '{iname}' starts from a relaxed star "
                                f"(make it with `starcrash b2pos DUMP -o {p.name}`)")
    try:
        return scio.read_pos(p)
    except scio.PosError as exc:
        raise inputs.InputError(str(exc)) from None


def prepare(directory: str | os.PathLike[str],
            warn: Callable[[str], None] | None = None) -> tuple[inputs.RunInput, str, bool]:
    """Read and validate the run folder before any work starts.

    Returns the parameters, the INAME ('' for a restart) and whether this is a
    restart. Raises `inputs.InputError` or `scio.DumpError` with a one-line message.
    ``warn`` receives warnings that do not stop the run (default: ignored).
    """
    d = Path(directory)
    if not d.is_dir():
        raise inputs.InputError(f"{d}: not a directory")
    run = inputs.read_input(d / "sph.input")
    restart_path = d / "restart.sph"
    restart = restart_path.exists()
    if restart:
        dump = scio.read_dump(restart_path)  # validates the whole file before the core reads it
        if not scio.checksum_path(restart_path).exists() and warn is not None:
            warn(f"restart.sph: no checksum file restart.sph{scio.CHECKSUM_SUFFIX} (a legacy "
                 f"dump): not verified")
        iname = ""
        if run.nnopt >= dump.n:
            raise inputs.InputError(f"sph.input: NNOPT={run.nnopt} must be below the N={dump.n} "
                                    f"particles of restart.sph")
    else:
        iname = inputs.read_init(d / "sph.init")
    inputs.validate(run, "sph.input", iname=iname or None, need_polytrope=not restart)
    if not restart and iname not in BUILT_INAMES:
        if iname in inputs.KNOWN_INAMES:
            raise inputs.InputError(
                f"sph.init: INAME='{iname}' is a StarCrash setup not yet available in this build"
                f" (available: {', '.join(BUILT_INAMES)})"
            )
        raise inputs.InputError(
            f"sph.init: unknown INAME '{iname}' (known: {', '.join(inputs.KNOWN_INAMES)})"
        )
    if not restart:
        for w in check_setup_files(d, run, iname):
            if warn is not None:
                warn(w)
    return run, iname, restart


# ---------------------------------------------------------------------------------------------
# Signals
# ---------------------------------------------------------------------------------------------


class _StopFlag:
    """Records the first stop signal; a second one restores the old handler and re-raises it."""

    def __init__(self, announce: bool = True) -> None:
        self.signum = 0
        self.announce = announce
        self._old: dict[int, object] = {}

    def install(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        for s in STOP_SIGNALS:
            try:
                self._old[s] = signal.signal(s, self._handler)
            except (ValueError, OSError):
                pass

    def restore(self) -> None:
        for s, old in self._old.items():
            try:
                signal.signal(s, old)  # type: ignore[arg-type]
            except (ValueError, OSError, TypeError):
                pass
        self._old.clear()

    def _handler(self, signum: int, frame: object) -> None:
        if self.signum:
            # second signal: give up at once (the dumps are atomic, so this is safe)
            self.restore()
            if signum == signal.SIGINT:
                raise KeyboardInterrupt
            signal.raise_signal(signum)
            return
        self.signum = signum
        if not self.announce:
            return
        try:
            sys.stderr.write(f"\nstarcrash: {signal.Signals(signum).name} received, stopping after "
                             f"this iteration and writing restart.sph (again to abort at once)\n")
            sys.stderr.flush()
        except (OSError, ValueError):
            pass


# ---------------------------------------------------------------------------------------------
# HDF5 beside the dumps
# ---------------------------------------------------------------------------------------------


class _SnapshotWriter:
    """Converts each new or rewritten outNNN.sph of the run folder into snapshot_NNN.hdf5."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.seen: dict[str, int] = {e.name: e.stat().st_mtime_ns for e in scio.iter_dumps(folder)}
        self.written: list[Path] = []

    def poll(self) -> None:
        from . import hdf5

        for e in scio.iter_dumps(self.folder):
            try:
                mt = e.stat().st_mtime_ns
            except OSError:
                continue
            if self.seen.get(e.name) == mt:
                continue
            self.seen[e.name] = mt
            target = hdf5.hdf5_name_for(e)
            hdf5.dump_to_hdf5(scio.read_dump(e), target)
            if target not in self.written:
                self.written.append(target)


# ---------------------------------------------------------------------------------------------
# The run
# ---------------------------------------------------------------------------------------------


def run(
    directory: str | os.PathLike[str],
    comm: object | None = None,
    *,
    quiet: bool = True,
    progress: Callable[[Progress], None] | None = None,
    progress_every: int = 10,
    hdf5: bool = False,
    handle_signals: bool = True,
    warn: Callable[[str], None] | None = None,
    timing: bool | None = None,
    info: Callable[[str], None] | None = None,
) -> RunSummary:
    """Run the StarCrash calculation in `directory` and return its summary.

    comm: an mpi4py communicator (default MPI.COMM_WORLD). quiet: silence the
    legacy per-iteration log of the core. progress(Progress) is called every
    `progress_every` iterations (and at the last) on rank 0 (a callback taking four
    arguments gets the older form progress(nit, t, dt, tf)). hdf5: also write
    snapshot_NNN.hdf5 beside every outNNN.sph (rank 0). handle_signals: SIGINT,
    SIGTERM and SIGUSR1 stop the run cleanly after the current iteration with
    restart.sph written, raising :class:`RunInterrupted` on every rank.
    warn(line) receives the validation warnings (rank 0). timing: the core prints its
    table of wall seconds by phase after each outNNN.sph and at the end (rank 0) -- True
    always, False never, None (default) only when not quiet, like the rest of its log.
    info(line) receives, once the folder is validated and locked (rank 0), the line
    ``formulation: ...`` that starcrash.x prints with its parameters
    (:func:`starcrash.variables.formulation`).
    """
    from mpi4py import MPI

    mpicomm = comm if comm is not None else MPI.COMM_WORLD
    root = mpicomm.Get_rank() == 0
    progress = _adapt_progress(progress)
    d = Path(directory).resolve()
    run_input, iname, restart = prepare(d, warn=warn if root else None)
    # one run per folder (module runlock; the protocol of starcrash.x): rank 0 holds the lock
    lock = runlock.RunLock(d)
    refusal = ""
    if root:
        try:
            lock.acquire()
        except runlock.FolderInUse as exc:
            refusal = str(exc)
    if mpicomm.Get_size() > 1:
        refusal = mpicomm.bcast(refusal, root=0)
    if refusal:
        raise RunError(refusal)
    if lock.note and warn is not None:
        warn(lock.note)
    if root and info is not None:
        info(f"formulation: {formulation_of(run_input)}")
        info(f"parallel: {parallel_text(mpicomm.Get_size(), core_threads())}")
    try:
        return _run_locked(d, mpicomm, run_input, iname, restart, quiet=quiet, progress=progress,
                           progress_every=progress_every, hdf5=hdf5,
                           handle_signals=handle_signals, timing=timing)
    finally:
        lock.release()


def _run_locked(d: Path, mpicomm: object, run_input: inputs.RunInput, iname: str, restart: bool,
                *, quiet: bool, progress: Callable[[Progress], None] | None, progress_every: int,
                hdf5: bool, handle_signals: bool, timing: bool | None) -> RunSummary:
    """The run of :func:`run` once the folder is locked."""
    from mpi4py import MPI

    from . import _core

    root = mpicomm.Get_rank() == 0
    start = time.perf_counter()
    stop = _StopFlag(announce=root)
    if handle_signals:
        stop.install()
    flag_local = np.zeros(1, dtype=np.int32)
    flag_all = np.zeros(1, dtype=np.int32)
    several = mpicomm.Get_size() > 1
    has_npout = hasattr(_core, "sc_npout")
    try:
        with _in_directory(d):
            _core.sc_set_input(**_core_arguments(run_input, quiet))
            if hasattr(_core, "sc_timers_config"):
                _core.sc_timers_config(-1 if timing is None else int(bool(timing)))
            ierr, msg = _core.sc_check_input("sph.input", 0 if restart else 1)
            if ierr != 0:
                raise inputs.InputError(_text(msg))
            ierr, msg = _core.sc_start(mpicomm.py2f(), iname or "   ",
                                       "restart.sph" if restart else "")
            if ierr != 0:
                raise RunError(_text(msg))
            snaps = _SnapshotWriter(d) if hdf5 and root else None
            t_first: float | None = None
            wall_first = time.perf_counter()
            e_ref: float | None = None
            nrelax_on = run_input.nrelax > 0
            done, t, nit = 0, float("nan"), -1
            while True:
                # all ranks leave at the same iteration: agree on the stop flag first
                flag_local[0] = stop.signum
                if several:
                    mpicomm.Allreduce(flag_local, flag_all, op=MPI.MAX)
                else:
                    flag_all[0] = flag_local[0]
                if flag_all[0] or done:
                    break
                done, t, dt, nit = _core.sc_step()
                if snaps is not None:
                    snaps.poll()
                if t_first is None:
                    t_first, wall_first = t, time.perf_counter()
                relaxing = nrelax_on and t < run_input.treloff
                if progress is not None and root and (done or nit % progress_every == 0):
                    etot = float(_core.sc_energies()[3])
                    if not relaxing and e_ref is None:
                        e_ref = etot
                    drift = None if relaxing or e_ref is None or e_ref == 0 else \
                        (etot - e_ref) / abs(e_ref)
                    now = time.perf_counter()
                    rate = (t - t_first) / (now - wall_first) if now > wall_first else 0.0
                    eta = (run_input.tf - t) / rate if rate > 0 and t > t_first else None
                    progress(Progress(nit=int(nit), t=float(t), tf=run_input.tf, dt=float(dt),
                                      etot=etot, energy_drift=drift, relaxing=relaxing,
                                      npout=int(_core.sc_npout()) if has_npout else None,
                                      elapsed=now - start, eta=eta, done=bool(done)))
                elif root and not relaxing and e_ref is None and progress is not None:
                    e_ref = float(_core.sc_energies()[3])
            if flag_all[0] and not done:
                ierr, msg = _core.sc_write_dump("restart.sph")
                _core.sc_finish()
                if ierr != 0:
                    raise RunError(_text(msg))
                raise RunInterrupted(int(nit) if nit >= 0 else 0, float(t) if nit >= 0 else 0.0,
                                     d / "restart.sph", int(flag_all[0]))
            epot, ekin, eint, etot, vir = _core.sc_energies()
            npart, nleft = _core.sc_npart()
            timed = timings(reduce="mean") if hasattr(_core, "sc_timers") else {}
            niter_timed = timed_iterations() if timed else 0
            _core.sc_finish()
    finally:
        stop.restore()
    summary = RunSummary(
        directory=d, npart=int(npart), nit=int(nit), t=float(t), epot=float(epot), ekin=float(ekin),
        eint=float(eint), etot=float(etot), virial=float(vir), gam=run_input.gam,
        amns=run_input.amns, rns=run_input.rns, wall_seconds=time.perf_counter() - start,
        nleft=int(nleft), timings=timed, timed_iterations=niter_timed,
        formulation=formulation_of(run_input), ranks=int(mpicomm.Get_size()),
        threads=core_threads(),
    )
    _add_history(summary, run_input)
    return summary


def core_threads() -> int:
    """The OpenMP threads per rank of the core (OMP_NUM_THREADS; 1 where it is unset). The core
    itself prints the warning when they exceed the cores this process may use."""
    from . import _core

    if not hasattr(_core, "sc_threads"):
        return 1
    return int(_core.sc_threads())


def parallel_text(ranks: int, threads: int) -> str:
    """'2 ranks x 1 OpenMP thread', as starcrash.x prints it after ``parallel:``."""
    return (f"{ranks} rank{'' if ranks == 1 else 's'} x {threads} OpenMP "
            f"thread{'' if threads == 1 else 's'}")


def formulation_of(run: inputs.RunInput) -> str:
    """The formulation of ``run`` in words: NGRADH, NKERNEL and NAV by name
    (:func:`starcrash.variables.formulation`)."""
    return variables.formulation(run.ngradh, run.nkernel, run.nav)


def timings(reduce: str = "local") -> dict[str, float]:
    """Wall seconds by phase of the core since the end of the last ``sc_start`` (in this process).

    Keys: :data:`TIMER_PHASES` (``"setup"`` is the start itself and is not in the total),
    ``"total"`` (the sum of the per-iteration phases: the wall time spent inside ``sc_step``)
    and ``"wall"`` (the wall time since the end of ``sc_start``). The accounting is exclusive:
    time in a phase nested in another (an all-reduce inside NENE) counts once, to the inner
    one. ``reduce``: ``"local"`` for this rank's seconds (no communication), ``"mean"`` or
    ``"max"`` over the ranks of the communicator of the run (collective: every rank must call
    it). Unit: seconds.
    """
    from . import _core

    if reduce not in ("local", "mean", "max"):
        raise ValueError(f"timings: reduce={reduce!r} is not one of 'local', 'mean', 'max'")
    tlocal, tmax, tmean, _niter, _nranks = _core.sc_timers(0 if reduce == "local" else 1)
    values = {"local": tlocal, "mean": tmean, "max": tmax}[reduce]
    keys = (*TIMER_PHASES, "total", "wall")
    return {k: float(v) for k, v in zip(keys, values, strict=True)}


def timed_iterations() -> int:
    """The iterations (``sc_step`` calls) that :func:`timings` covers."""
    from . import _core

    return int(_core.sc_timers(0)[3])


def _adapt_progress(cb: Callable[..., None] | None) -> Callable[[Progress], None] | None:
    """Accept the older callback form progress(nit, t, dt, tf) as well as progress(Progress)."""
    if cb is None:
        return None
    import inspect

    try:
        params = [p for p in inspect.signature(cb).parameters.values()
                  if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    except (TypeError, ValueError):
        return cb
    if len(params) >= 4:
        return lambda p: cb(p.nit, p.t, p.dt, p.tf)
    return cb


def _text(msg: bytes | str) -> str:
    if isinstance(msg, bytes):
        msg = msg.decode(errors="replace")
    return str(msg).strip()


def energy_drift(t: np.ndarray, etot: np.ndarray, t_start: float
                 ) -> tuple[float, float, tuple[float, float]] | None:
    """Relative change of E after `t_start`: (end - start)/|start|, the max |E - E_start|/|E_start|
    and the time span used; None with fewer than two rows after `t_start`.

    With a finite `t_start` (TRELOFF) the first row at t >= t_start is still the relaxed state:
    it is written before the relaxation-off switch sets v = Omega x r, so the dynamical phase
    starts one row later.
    """
    sel = t >= t_start
    if np.isfinite(t_start) and np.any(sel):
        sel[np.argmax(sel)] = False
    if np.count_nonzero(sel) < 2:
        return None
    e = etot[sel]
    e0 = e[0]
    span = (float(t[sel][0]), float(t[sel][-1]))
    return float((e[-1] - e0) / abs(e0)), float(np.max(np.abs(e - e0)) / abs(e0)), span


def _add_history(summary: RunSummary, run_input: inputs.RunInput) -> None:
    d = summary.directory
    energy = d / "energy.sph"
    if energy.exists():
        hist = scio.read_energy(energy)
        t_dyn = run_input.treloff if run_input.nrelax > 0 else -math.inf
        res = energy_drift(np.asarray(hist["t"]), np.asarray(hist["etot"]), t_dyn)
        if res is not None and t_dyn < summary.t:
            summary.energy_drift, summary.energy_drift_max, summary.dynamical_span = res
    summary.files = sorted(p.name for p in d.iterdir()
                           if (p.suffix == ".sph" and p.name != "sph.input") or p.suffix == ".hdf5")
