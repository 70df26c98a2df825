"""Where the energy error of a self-gravitating run comes from: gravity, or the hydrodynamics.

Drives a run folder through the core step by step (as `starcrash run` does) and integrates, with
the trapezoidal rule over the steps, the work of the self-gravity force, P_g = sum m v . g (v the
synchronised velocity v^n of ENOUT). If g were minus the gradient of the reported potential energy W
(divided by m), W(t) - W(0) would equal -integral P_g dt. Their difference is the part of the energy
error that belongs to the gravity solver (the mesh force is not the gradient of the mesh energy; a
box that moves, NGR = 2, changes W without any force); the rest, E error minus that, belongs to the
hydrodynamics and the time integration.

    python benchmarks/energy_budget.py RUNDIR [RUNDIR ...]

Each RUNDIR holds sph.input and restart.sph (e.g. built by inputs/evrard/make_evrard.py) or
sph.input + sph.init (+ pos.sph); it is run in a temporary copy. Prints, per run, the max |dE/E|,
the gravity part max |(W - W0 + int P_g)/E0| and the rest, and the peaks of the kinetic and
thermal energies with their times (Evrard: the 1D reference gives 0.451 at t = 0.88 and 1.761 at
t = 1.07).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np


def budget(rundir: Path) -> dict[str, float]:
    """Run `rundir` (a copy) to its TF; the energy split (relative to |E0|) and the step count."""
    from mpi4py import MPI

    from starcrash import _core, driver, inputs

    comm = MPI.COMM_WORLD
    work = Path(tempfile.mkdtemp(prefix="scbudget_"))
    for f in rundir.iterdir():
        if f.is_file() and f.name != "starcrash.lock":
            shutil.copy(f, work / f.name)
    run = inputs.read_input(work / "sph.input")
    old = Path.cwd()
    import os
    os.chdir(work)
    try:
        _core.sc_set_input(**driver._core_arguments(run, True))
        restart = "restart.sph" if (work / "restart.sph").exists() else ""
        code = "" if restart else inputs.read_init(work / "sph.init")
        ierr, msg = _core.sc_start(comm.py2f(), code, restart)
        if ierr != 0:
            raise SystemExit(f"energy_budget: {msg.decode(errors='replace').strip()}")
        n, _ = _core.sc_npart()
        times, etot, epot, power, ekin, eint = [], [], [], [], [], []
        done = False
        while not done:
            done, t, dt, _nit = _core.sc_step()
            w, k, u, e, _vir = _core.sc_energies()
            x, y, z, vx, vy, vz, m, *_r, ax, ay, az, _pot, _nn = _core.sc_get_particles(n)
            gx, gy, gz = _core.sc_get_gravity(n)
            # the synchronised velocity of ENOUT (history_io): v^n = v - dt/2 a
            vsx, vsy, vsz = vx - 0.5 * dt * ax, vy - 0.5 * dt * ay, vz - 0.5 * dt * az
            times.append(t)
            etot.append(e)
            epot.append(w)
            ekin.append(k)
            eint.append(u)
            power.append(float(np.sum(m * (vsx * gx + vsy * gy + vsz * gz))))
        _core.sc_finish()
    finally:
        os.chdir(old)
        shutil.rmtree(work, ignore_errors=True)
    t, e, w, p = (np.asarray(v) for v in (times, etot, epot, power))
    work_g = np.concatenate([[0.0], np.cumsum(0.5 * (p[1:] + p[:-1]) * np.diff(t))])
    e0 = abs(e[0])
    grav = (w - w[0] + work_g) / e0
    total = (e - e[0]) / e0
    kin, th = np.asarray(ekin), np.asarray(eint)
    return {"steps": len(t), "total": float(np.max(np.abs(total))),
            "gravity": float(np.max(np.abs(grav))), "rest": float(np.max(np.abs(total - grav))),
            "total_end": float(total[-1]), "gravity_end": float(grav[-1]),
            "tmax": float(kin.max()), "t_tmax": float(t[kin.argmax()]),
            "umax": float(th.max()), "t_umax": float(t[th.argmax()])}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("rundirs", nargs="+", type=Path)
    a = ap.parse_args(argv)
    print(f"{'run':40s} {'steps':>6s} {'max|dE/E|':>10s} {'gravity':>10s} {'rest':>10s} "
          f"{'E end':>10s} {'grav end':>10s}  T_max (t)  U_max (t)")
    for d in a.rundirs:
        r = budget(d)
        print(f"{str(d):40s} {r['steps']:6d} {r['total']:10.2e} {r['gravity']:10.2e} "
              f"{r['rest']:10.2e} {r['total_end']:+10.2e} {r['gravity_end']:+10.2e}  "
              f"{r['tmax']:.3f} ({r['t_tmax']:.2f})  {r['umax']:.3f} ({r['t_umax']:.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
