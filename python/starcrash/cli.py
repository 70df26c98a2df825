"""The ``starcrash`` command.

    starcrash run DIR        run the calculation in DIR (also under mpirun)
    starcrash info FILE      summarise a legacy dump (outNNN.sph / restart.sph)

Errors in the inputs are reported as one line naming the file and the field,
with exit code 2, before any file is written.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from . import inputs
from . import io as scio


def _progress_printer() -> "callable":
    start = time.perf_counter()

    def report(nit: int, t: float, dt: float, tf: float) -> None:
        elapsed = time.perf_counter() - start
        eta = elapsed * (tf - t) / t if t > 0 else float("nan")
        print(f"  iteration {nit:6d}  t = {t:9.4f} / {tf:g}  dt = {dt:.3e}  elapsed {elapsed:7.1f} s"
              f"  ETA {eta:7.1f} s", flush=True)

    return report


def _cmd_run(args: argparse.Namespace) -> int:
    from . import driver

    from mpi4py import MPI

    rank = MPI.COMM_WORLD.Get_rank()
    summary = driver.run(
        args.directory,
        quiet=not args.verbose,
        progress=None if args.verbose else _progress_printer(),
        progress_every=args.progress_every,
    )
    if rank == 0:
        print(summary.format())
    return 0


def _cmd_info(args: argparse.Namespace) -> int:
    d = scio.read_dump(args.file)
    m = np.asarray(d.am)
    r = np.sqrt(np.asarray(d.x) ** 2 + np.asarray(d.y) ** 2 + np.asarray(d.z) ** 2)
    print(f"{args.file}: StarCrash dump, {d.realsize}-byte reals, byte order '{d.byteorder}'")
    print(f"  t = {d.t:.6g}   NIT = {d.nit}   NOUT = {d.nout}   N = {d.n}   NLEFT = {d.nleft}")
    print(f"  mass: total {m.sum():.6g}, star 1 {m[: d.nleft].sum():.6g}, star 2 {m[d.nleft:].sum():.6g}")
    print(f"  extent: x [{np.min(d.x):.4g}, {np.max(d.x):.4g}]  y [{np.min(d.y):.4g}, {np.max(d.y):.4g}]"
          f"  z [{np.min(d.z):.4g}, {np.max(d.z):.4g}]  r_max {r.max():.4g}")
    print(f"  h: [{np.min(d.hp):.4g}, {np.max(d.hp):.4g}]   rho: [{np.min(d.rho):.4g}, {np.max(d.rho):.4g}]")
    w = 0.5 * np.sum(m * np.asarray(d.grpot))
    v2 = np.asarray(d.vx) ** 2 + np.asarray(d.vy) ** 2 + np.asarray(d.vz) ** 2
    u = np.sum(m * np.asarray(d.a) * np.asarray(d.rho) ** (d.gam - 1.0)) / (d.gam - 1.0)
    print(f"  energies: W = {w:.6g}  T = {0.5 * np.sum(m * v2):.6g} (leapfrog v)  U = {u:.6g}")
    print(f"  GAM = {d.gam}  NNOPT = {d.nnopt}  NAV = {d.nav}  NGR = {d.ngr}  NRELAX = {d.nrelax}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="starcrash", description="StarCrash SPH: run and inspect stellar-collision"
                                " calculations (legacy StarCrash 1.0 inputs and files).")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run the calculation in a folder with sph.input and sph.init (or restart.sph)")
    r.add_argument("directory", help="run folder")
    r.add_argument("-v", "--verbose", action="store_true", help="print the original per-iteration log")
    r.add_argument("--progress-every", type=int, default=10, metavar="K", help="progress line every K iterations")
    r.set_defaults(func=_cmd_run)
    i = sub.add_parser("info", help="summarise a dump file (outNNN.sph, restart.sph)")
    i.add_argument("file")
    i.set_defaults(func=_cmd_info)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (inputs.InputError, scio.DumpError) as exc:
        print(f"starcrash: error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # the driver's RunError and file errors
        from .driver import RunError

        if isinstance(exc, (RunError, OSError)):
            print(f"starcrash: error: {exc}", file=sys.stderr)
            return 2
        raise


if __name__ == "__main__":
    sys.exit(main())
