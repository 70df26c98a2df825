"""Cost and accuracy of the self-gravity: StarCrash's CIC mesh (NGRADH = 0, QGRAV) against the
kernel-softened gravity of NGRADH = 1 (fortran/gravity_short.f90), on the same particles.

For each snapshot, both gravities are timed alternately (A B A B ..., wall seconds per call, the
median of `--repeat` calls each, after one untimed call), after the density step of NGRADH = 1
(h solved). With --direct, the forces and W are also compared with direct O(N^2) summation
(tests/sph_numpy.kernel_softened_gravity, minutes at 15k particles).

    python benchmarks/bench_gravity.py [--repeat 5] [--direct] [DUMP[:NGR] ...]

Without dumps: the reference runs' relaxed 1es star (NGR = 1, box +-1.5) and the hy1_ngr2
collision at t = 0, 3 and 6 (NGR = 2), from ../shared/reference (STARCRASH_SHARED).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("STARCRASH_SHARED", REPO.parent / "shared"))
DEFAULT = [f"{SHARED}/reference/1es/out010.sph:1"] + [
    f"{SHARED}/reference/hy1_ngr2/out{k:03d}.sph:2" for k in (0, 6, 12)]
BOX = dict(xgrmin=-1.5, xgrmax=1.5, ygrmin=-1.5, ygrmax=1.5, zgrmin=-1.5, zgrmax=1.5)


def measure(path: Path, ngr: int, repeat: int, direct: bool) -> dict[str, float]:
    sys.path.insert(0, str(REPO / "tests"))
    from corehelp import comm_handle, core, load_particles, set_input
    from starcrash import io

    d = io.read_dump(path)
    x = np.stack([d.x, d.y, d.z], axis=1).astype(float)
    m = d.am.astype(float)
    n = len(m)
    times: dict[int, list[float]] = {0: [], 1: []}
    result: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    rs = 0.0
    for k in range(repeat + 1):
        for ngradh in (0, 1):
            set_input(n=n, nnopt=int(d.nnopt), nnmax=600, gam=float(d.gam), nrelax=0, ngr=ngr,
                      hmax=-1.0, ngradh=1, nkernel=0, ngrav=64, **BOX)
            load_particles(*x.T, m, d.hp.astype(float).copy(), d.a.astype(float))
            h, _rho, _nn, _psi = core().sc_nene_rhos(n)
            set_input(n=n, nnopt=int(d.nnopt), nnmax=600, gam=float(d.gam), nrelax=0, ngr=ngr,
                      hmax=-1.0, ngradh=ngradh, nkernel=0, ngrav=64, **BOX)
            t0 = time.perf_counter()
            gx, gy, gz, pot, _npout, rsk = core().sc_self_gravity(comm_handle(), n)
            if k > 0:
                times[ngradh].append(time.perf_counter() - t0)
            result[ngradh] = (np.stack([gx, gy, gz], axis=1), pot)
            rs = max(rs, rsk)
    out = {"n": n, "t": float(d.t), "qgrav": float(np.median(times[0])),
           "ngradh1": float(np.median(times[1])), "rs": rs,
           "extent": float(np.max(np.abs(x)))}
    if direct:
        from sph_numpy import kernel_softened_gravity, softened_potential_table

        pot_d, g_d = kernel_softened_gravity(x, m, h, 0, softened_potential_table(0))
        for ngradh, (g, pot) in result.items():
            err = np.linalg.norm(g - g_d, axis=1) / np.linalg.norm(g_d, axis=1)
            out[f"force{ngradh}"] = float(np.sqrt(np.mean(err**2)))
            out[f"w{ngradh}"] = float(np.sum(m * pot) / np.sum(m * pot_d) - 1.0)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dumps", nargs="*", default=DEFAULT, help="DUMP[:NGR] (NGR 1: box +-1.5)")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--direct", action="store_true", help="also compare with direct summation")
    a = ap.parse_args(argv)
    head = f"{'snapshot':44s} {'N':>6s} {'t':>5s} {'extent':>6s} {'rs':>7s} {'QGRAV s':>8s} " \
           f"{'NGRADH=1 s':>10s} {'ratio':>6s}"
    if a.direct:
        head += "  force rms (0 / 1)    W rel (0 / 1)"
    print(head)
    for spec in a.dumps:
        path, _, ngr = spec.partition(":")
        r = measure(Path(path), int(ngr or 2), a.repeat, a.direct)
        line = (f"{Path(path).parent.name + '/' + Path(path).name:44s} {r['n']:6d} {r['t']:5.2f} "
                f"{r['extent']:6.2f} {r['rs']:7.4f} {r['qgrav']:8.4f} {r['ngradh1']:10.4f} "
                f"{r['ngradh1'] / r['qgrav']:6.1f}")
        if a.direct:
            line += (f"  {r['force0']:.2e} / {r['force1']:.2e}  "
                     f"{r['w0']:+.1e} / {r['w1']:+.1e}")
        print(line, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
