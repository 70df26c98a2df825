#!/usr/bin/env python3
"""Build the Evrard (1988) adiabatic collapse as a StarCrash run folder.

    python make_evrard.py [--n N] [--input SPH_INPUT] DIR      (also under mpirun)

A cold gas sphere at rest with rho = M / (2 pi R^2 r) inside R (M = R = G = 1), Gamma = 5/3 and
u = 0.05 per unit mass: about N equal-mass particles on an FCC lattice stretched radially
(r -> R (r/R)^(3/2)), h from the local density and 10 NENE + ADJUST passes (with NGRADH = 1
in the sph.input: the grad-h solve of the run's start, with its NKERNEL), A from that SPH
density (starcrash.initial.evrard). The run parameters come from the sph.input beside this
script (Monaghan AV, NGR = 2, TF = 3); DIR gets that sph.input (with N set to the particle count)
and a restart.sph made by the core after LFSTART. Continue it with `starcrash run DIR` or
`starcrash.x` in DIR.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from starcrash import initial, inputs

HERE = Path(__file__).resolve().parent
#: thermal energy per unit mass of Evrard's initial sphere
U0 = 0.05


def main(argv: list[str] | None = None) -> int:
    """Build the run folder; return the exit status (2 on bad input)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("directory", help="run folder to create (sph.input and restart.sph)")
    ap.add_argument("--n", type=int, default=16000, help="approximate particle count (16000)")
    ap.add_argument("--input", default=str(HERE / "sph.input"), help="run parameters (sph.input)")
    args = ap.parse_args(argv)
    try:
        run = inputs.read_input(args.input)
        if args.n < 10:
            raise inputs.InputError(f"--n={args.n} must be >= 10")
        p = initial.evrard(args.n, nnopt=run.nnopt, gam=run.gam, u0=U0, ngradh=run.ngradh,
                           nkernel=run.nkernel)
        dump = initial.write_run(args.directory, *p.arrays(), run)
    except (inputs.InputError, initial.InitialConditionError) as exc:
        print(f"make_evrard: error: {exc}", file=sys.stderr)
        return 2
    from mpi4py import MPI

    if MPI.COMM_WORLD.Get_rank() == 0:
        print(f"Evrard sphere: {p.n} particles, M = 1, R = 1, u = {U0}, Gamma = {run.gam:.4g}; "
              f"analytic W = -2/3, U = {U0}, E = {U0 - 2.0 / 3.0:.4f}; "
              f"free-fall time {math.pi / 2 / math.sqrt(2):.3f}")
        print(f"wrote {Path(args.directory) / 'sph.input'} and {dump}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
