"""A star from a MESA profile (INAME 'erg'): relax it, release it, and print the issue's targets.

    python benchmarks/mesa_star.py PROFILE [--n 20000] [--relax 5] [--release 10] [--np 1]
                                           [--nnopt 48] [--nkernel 0] [--densityexponent 0.5]
                                           [--keep DIR]

Builds the star with NGRADH = 1, NINTVAR = 2, NEOS = 1 (ideal gas + radiation, mu from the
profile's composition), MUNIT = 1 Msun, RUNIT = 1 Rsun, NGR = 2, relaxes it with the drag
(NRELAX = 1, TRELAX = 0.5) to t = --relax, then releases it (NRELAX = 0, the Cullen-Dehnen AV,
NAV = 4, ALPHA = 1, BETA = 2) for --release more time units (dynamical times: sqrt(R^3/(G M)) is
about 1 code unit for the Sun) and prints

* the rms relative deviation of the SPH density and pressure from the profile's over
  0.05 < r/R < 0.9 (targets 4% and 5%), and the virial ratio (3 int P dV + W + 2T)/|W| of the
  EOS's own pressure (target 1e-3), after the relaxation;
* the change of the radius enclosing 90% of the mass and the total-energy drift over the
  release (targets 1% and 1e-4).

The shared profiles: ../shared/data/mesa/sun_like_1Msun_4.79Gyr.profile.data and
ms_2Msun_148Myr.profile.data. The runs go through starcrash.x under mpirun (--np ranks).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from starcrash import analysis, mesa
from starcrash import io as scio


def _input(settings: dict[str, str]) -> str:
    return " &INPUT\n" + "".join(f" {k}= {v} ,\n" for k, v in settings.items()) + " &END\n"


def _run(folder: Path, nranks: int) -> float:
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    exe = shutil.which("starcrash.x") or str(Path(sys.executable).with_name("starcrash.x"))
    t0 = time.perf_counter()
    proc = subprocess.run(["mpirun", "-n", str(nranks), exe], cwd=folder, env=env,
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"mesa_star: the run in {folder} failed:\n{proc.stderr[-2000:]}")
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("profile", type=Path)
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--relax", type=float, default=5.0)
    ap.add_argument("--release", type=float, default=10.0)
    ap.add_argument("--np", type=int, default=1, dest="nranks")
    ap.add_argument("--nnopt", type=int, default=48)
    ap.add_argument("--nkernel", type=int, default=0)
    ap.add_argument("--densityexponent", type=float, default=0.5,
                    help="DENSITYEXPONENT: number density ~ rho^DE (1: equal masses)")
    ap.add_argument("--keep", type=Path, help="build the runs here and keep them")
    args = ap.parse_args(argv)
    prof = mesa.read_mesa_profile(args.profile)
    work = args.keep or Path(tempfile.mkdtemp(prefix="scmesa_"))
    relax, release = work / "relax", work / "release"
    for d in (relax, release):
        if d.exists():
            shutil.rmtree(d)
        d.mkdir(parents=True)
    shutil.copy(args.profile, relax / "star.data")
    base = {"TF": repr(args.relax), "DTOUT": repr(args.relax), "GAM": "1.6666666666666667",
            "N": str(args.n), "NNOPT": str(args.nnopt), "NKERNEL": str(args.nkernel),
            "NGR": "2", "XGRLIM": "3.0", "YGRLIM": "3.0", "ZGRLIM": "3.0", "NGRADH": "1",
            "NINTVAR": "2", "NEOS": "1", "DUMPBYTES": "8", "PROFILEFILE": "'star.data'",
            "DENSITYEXPONENT": repr(args.densityexponent)}
    (relax / "sph.input").write_text(_input(base | {"NRELAX": "1", "TRELAX": "0.5"}))
    (relax / "sph.init").write_text(" &INITT\n INAME='erg'\n /\n")
    t_relax = _run(relax, args.nranks)
    last = scio.iter_dumps(relax)[-1]   # the state at t = --relax (restart.sph may be older)
    dump = scio.read_dump(last)
    cmp = analysis.compare_to_profile(dump, prof)
    vir = analysis.virial_ratio(dump)
    print(f"{args.profile.name}: {dump.n} particles (N = {args.n}, NNOPT = {args.nnopt}, "
          f"NKERNEL = {args.nkernel}, DENSITYEXPONENT = {args.densityexponent:g}), relaxed to "
          f"t = {dump.t:g} in {t_relax:.0f} s")
    print(f"  density  rms deviation over 0.05 < r/R < 0.9: {100 * cmp.rms_rho:.2f}%  "
          f"(target 4%)")
    print(f"  pressure rms deviation over 0.05 < r/R < 0.9: {100 * cmp.rms_pressure:.2f}%  "
          f"(target 5%)")
    print(f"  virial ratio (3 int P dV + W + 2T)/|W|: {vir:.2e}  (target 1e-3)")

    shutil.copy(last, release / "restart.sph")   # a dump is a restart
    shutil.copy(scio.checksum_path(last), scio.checksum_path(release / "restart.sph"))
    for name in ("star.data", "sph.init"):
        shutil.copy(relax / name, release / name)
    t_end = float(dump.t) + args.release
    (release / "sph.input").write_text(_input(base | {
        "TF": repr(t_end), "DTOUT": repr(args.release / 10.0), "NRELAX": "0", "NAV": "4",
        "ALPHA": "1.0", "BETA": "2.0", "ETA2": "0.01"}))
    t_rel = _run(release, args.nranks)
    en = scio.read_energy(release / "energy.sph")
    e = np.asarray(en.etot, dtype=float)
    r90 = [analysis.mass_radius(d.pos, d.am) for d in map(scio.read_dump,
                                                         scio.iter_dumps(release))]
    print(f"  released for {args.release:g} time units ({t_rel:.0f} s): R90 {r90[0]:.4f} -> "
          f"{r90[-1]:.4f}, max change {100 * max(abs(r / r90[0] - 1) for r in r90):.2f}% "
          f"(target 1%)")
    print(f"  total energy: max |dE/E| {np.max(np.abs(e - e[0])) / abs(e[0]):.2e} "
          f"(target 1e-4)")
    if args.keep is None:
        shutil.rmtree(work)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
