"""Dissipation of the artificial viscosity in a corotating binary: NAV = 4 (Cullen-Dehnen switch)
against NAV = 2 (Monaghan, constant alpha), both with NGRADH = 1 and the same ALPHA = 1, BETA = 2.

The workflow a user follows (README "Conservative SPH"): a reference star (1es, the star of the
2cr reference pos.sph, or 1em with --star 1em) relaxed with NGRADH = 1 to t = 10, `starcrash
b2pos`, the 2cr reference inputs (corotating relaxation of the pair at SEP0 = 3 to TRELOFF = 2,
or --treloff), then the dynamical phase for two orbits (to TRELOFF + 46, the orbital period is
22.8) once with each NAV from the same relaxed state. In a binary in equilibrium the AV has
nothing to capture: every bit of entropy it adds is spurious heating. Printed per dump: the
entropy gained, sum m (A - A0) / sum m A0, in all and in the half of the particles above the
median density (the stars' bodies, without their surfaces), and the largest distance of a
particle from the centre of mass.

    python benchmarks/av_binary.py [--star 1es|1em] [--treloff 2] [--tf T] [--workdir DIR]

About 10 minutes on 2 cores for 1es (the two dynamical runs in parallel), 5 for 1em.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def reference() -> Path:
    """The reference runs (../shared/reference, or STARCRASH_SHARED/reference)."""
    base = Path(os.environ.get("STARCRASH_SHARED", REPO.parent / "shared"))
    return base / "reference"


def edit(path: Path, **values: str) -> None:
    """Set variables of an existing sph.input (each must occur once)."""
    text = path.read_text()
    for name, value in values.items():
        text, count = re.subn(rf"^ {name}= [^,]*", f" {name}= {value}", text, flags=re.M)
        if count != 1:
            raise SystemExit(f"av_binary: {path}: {name} not found once")
    path.write_text(text)


def run(folder: Path, wait: bool = True) -> subprocess.Popen:
    log = open(folder / "run.log", "w")
    proc = subprocess.Popen([sys.executable, "-m", "starcrash.cli", "run", str(folder)],
                            stdout=log, stderr=subprocess.STDOUT)
    if wait and proc.wait() != 0:
        raise SystemExit(f"av_binary: the run in {folder} failed (see its run.log)")
    return proc


def main(argv: list[str] | None = None) -> int:
    from starcrash import io as scio

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tf", type=float, default=None,
                    help="end of the dynamical phase (default TRELOFF + 46, two orbits)")
    ap.add_argument("--treloff", type=float, default=2.0,
                    help="end of the corotating relaxation (2, the 2cr reference inputs')")
    ap.add_argument("--star", choices=("1es", "1em"), default="1es",
                    help="the reference star the pair is made of (1es: the 2cr reference inputs' "
                         "lattice star; 1em: 4000 equal-mass particles off a lattice)")
    ap.add_argument("--workdir", type=Path, help="keep the runs here (default: a temporary folder)")
    a = ap.parse_args(argv)
    tf = a.treloff + 46.0 if a.tf is None else a.tf
    ref = reference()
    work = a.workdir or Path(tempfile.mkdtemp(prefix="av_binary_"))
    work.mkdir(parents=True, exist_ok=True)
    star = work / a.star
    star.mkdir(exist_ok=True)
    for f in ("sph.input", "sph.init"):
        shutil.copy(ref / a.star / f, star / f)
    edit(star / "sph.input", SOL="1000.0 ,\n NGRADH= 1")
    run(star)
    pair = work / "2cr"
    pair.mkdir(exist_ok=True)
    subprocess.run([sys.executable, "-m", "starcrash.cli", "b2pos", str(star / "out010.sph"),
                    "-o", str(pair / "pos.sph")], check=True, capture_output=True)
    for f in ("sph.input", "sph.init"):
        shutil.copy(ref / "2cr" / f, pair / f)
    # DTOUT = 4 already here, so that the dynamical runs' dumps fall every 4 time units
    edit(pair / "sph.input", SOL="1000.0 ,\n NGRADH= 1 ,\n DUMPBYTES= 8", TF=str(a.treloff),
         TRELOFF=str(a.treloff), DTOUT="4.0")
    run(pair)
    procs = {}
    for nav in (2, 4):
        d = work / f"nav{nav}"
        d.mkdir(exist_ok=True)
        for f in ("restart.sph", "restart.aux", "sph.init", "sph.input"):
            shutil.copy(pair / f, d / f)
        edit(d / "sph.input", TF=str(tf), NAV=str(nav), ALPHA="1.0", BETA="2.0")
        procs[nav] = run(d, wait=False)
    for nav, p in procs.items():
        if p.wait() != 0:
            raise SystemExit(f"av_binary: the NAV = {nav} run failed (see its run.log)")
    start = scio.read_dump(pair / "restart.sph")   # A is constant while relaxing
    m = np.asarray(start.am, dtype=float)
    a0 = np.asarray(start.a, dtype=float)
    s0 = float(np.sum(m * a0))
    print("entropy gained sum m (A - A0)/sum m A0: all particles | the denser half | r_max")
    for nav in (2, 4):
        print(f"NAV = {nav}:")
        for f in sorted((work / f"nav{nav}").glob("out*.sph")):
            d = scio.read_dump(f)
            ai = np.asarray(d.a, dtype=float)
            rho = np.asarray(d.rho, dtype=float)
            dense = rho > np.median(rho)
            gain = float(np.sum(m * (ai - a0))) / s0
            gain_dense = float(np.sum((m * (ai - a0))[dense])) / s0
            pos = np.asarray(d.pos, dtype=float)
            com = np.sum(m[:, None] * pos, axis=0) / np.sum(m)
            rmax = float(np.max(np.linalg.norm(pos - com, axis=1)))
            print(f"  t = {d.t:6.2f}: {gain:.2e} | {gain_dense:.2e} | {rmax:.2f}")
    print(f"runs in {work}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
