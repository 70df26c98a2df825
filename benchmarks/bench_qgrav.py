"""Time QGRAV (spec §6) alone: K calls at NGRAV on a fixed box, through starcrash._core.

Usage: ``[mpirun -n R] python benchmarks/bench_qgrav.py [--ngrav 64] [--calls 200] [--n 20000]``

Every rank passes the same particles (a uniform sphere of radius 1, box +-1.5, NGR = 1 as
the 1es benchmark; --ngr 2 takes the box from the particle extent, spec §6.1, and the
particles alternate between two scales, so that the Green's spectrum is recomputed at every
call, §6.2). One untimed call first (planning, the Green's spectrum), then --calls
timed calls; prints the CPU seconds per call of the busiest rank (time.process_time)
and the wall seconds per call. --repeat R keeps the fastest of R blocks of --calls.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from starcrash import _core


def main() -> None:
    """Parse the options, run the timed calls, print one line on rank 0."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--ngrav", type=int, default=64)
    ap.add_argument("--calls", type=int, default=200)
    ap.add_argument("--n", type=int, default=20000, help="particles")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--ngr", type=int, default=1, help="1 (fixed box) or 2 (moving box)")
    args = ap.parse_args()
    fcomm, rank, size = _core.sc_gravity_comm_world()
    rng = np.random.default_rng(7)
    pts = rng.uniform(-1.0, 1.0, size=(3 * args.n, 3))
    pos = pts[np.sum(pts**2, axis=1) < 1.0][: args.n]
    x, y, z = (pos[:, k].copy() for k in range(3))
    am = np.full(len(x), 1.0 / len(x))
    box = np.array([-1.5, 1.5, -1.5, 1.5, -1.5, 1.5, 0.0, 0.0, 0.0])
    _core.sc_qgrav(fcomm, args.ngrav, x, y, z, am, args.ngr, box, 0.0, 1)
    best_cpu, best_wall = np.inf, np.inf
    # NGR = 2: alternate between the particles and a copy 0.1 % larger, so that the extent,
    # hence the spacing and the Green's spectrum, change at every call.
    xs = [(x, y, z), (x * 1.001, y * 1.001, z * 1.001)]
    for _ in range(args.repeat):
        c0, w0 = time.process_time(), time.perf_counter()
        for k in range(args.calls):
            _core.sc_qgrav(fcomm, args.ngrav, *xs[k % 2], am, args.ngr, box, 0.0, 1)
        cpu = (time.process_time() - c0) / args.calls
        wall = (time.perf_counter() - w0) / args.calls
        if size > 1:
            from mpi4py import MPI
            cpu = MPI.COMM_WORLD.allreduce(cpu, op=MPI.MAX)
            wall = MPI.COMM_WORLD.allreduce(wall, op=MPI.MAX)
        best_cpu, best_wall = min(best_cpu, cpu), min(best_wall, wall)
    if rank == 0:
        print(f"qgrav NGRAV={args.ngrav} NGR={args.ngr} N={len(x)} ranks={size} "
              f"calls={args.calls}: "
              f"{best_cpu * 1e3:.2f} CPU-ms/call, {best_wall * 1e3:.2f} wall-ms/call")
    _core.sc_gravity_finalize()


if __name__ == "__main__":
    main()
