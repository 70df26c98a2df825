#!/usr/bin/env python3
"""Build a Sedov-Taylor blast wave as a StarCrash run folder.

    python make_sedov.py [--n N] [--energy E] [--input SPH_INPUT] DIR      (also under mpirun)

A cold uniform sphere at rest (rho = 1, radius 1, u = 1e-6 per unit mass, no gravity) of about
N equal-mass particles on an FCC lattice; the energy E (default 1) is put into the particles
within 2h of the centre, weighted by the kernel (starcrash.initial.sedov). For Gamma = 5/3 the
shock radius is R(t) = 1.15167 (E t^2 / rho)^(1/5) until it nears the edge (R = 1 at t = 0.70
for E = 1). The run parameters come from the sph.input beside this script (Monaghan AV, NGR = 0,
TF = 0.5); DIR gets that sph.input and a restart.sph made by the core after LFSTART. Its
NGRADH and NKERNEL are the formulation the h and densities are built with (NGRADH = 1: the
grad-h solve of the run's start), so that the thermal energy is exactly E + u M in the run.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from starcrash import initial, inputs

HERE = Path(__file__).resolve().parent


def main(argv: list[str] | None = None) -> int:
    """Build the run folder; return the exit status (2 on bad input)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("directory", help="run folder to create (sph.input and restart.sph)")
    ap.add_argument("--n", type=int, default=20000, help="approximate particle count (20000)")
    ap.add_argument("--energy", type=float, default=1.0, help="blast energy E (1.0)")
    ap.add_argument("--input", default=str(HERE / "sph.input"), help="run parameters (sph.input)")
    args = ap.parse_args(argv)
    try:
        run = inputs.read_input(args.input)
        if args.n < 100:
            raise inputs.InputError(f"--n={args.n} must be >= 100")
        if not args.energy > 0:
            raise inputs.InputError(f"--energy={args.energy} must be > 0")
        p = initial.sedov(args.n, nnopt=run.nnopt, gam=run.gam, energy=args.energy,
                          ngradh=run.ngradh, nkernel=run.nkernel)
        dump = initial.write_run(args.directory, *p.arrays(), run)
    except (inputs.InputError, initial.InitialConditionError) as exc:
        print(f"make_sedov: error: {exc}", file=sys.stderr)
        return 2
    from mpi4py import MPI

    if MPI.COMM_WORLD.Get_rank() == 0:
        times = ", ".join(f"R({t:g}) = {float(initial.sedov_radius(t, args.energy)):.3f}"
                          for t in (0.1, 0.2, 0.3, 0.4, 0.5))
        print(f"Sedov blast: {p.n} particles, rho = 1, radius 1, E = {args.energy:g}; {times}")
        print(f"wrote {Path(args.directory) / 'sph.input'} and {dump}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
