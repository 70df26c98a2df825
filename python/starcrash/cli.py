"""The ``starcrash`` command: one program for the whole workflow of a StarCrash run.

    starcrash init DIR --setup 1es [--n 20000 --gam 2 ...]   write sph.input / sph.init
    starcrash run DIR [--hdf5]                               run it (also under mpirun)
    starcrash info FILE|DIR...                               summarise dumps / run folders
    starcrash convert FILE... --to hdf5|sph                  legacy dump <-> GADGET HDF5
    starcrash plot DIR                                       PNG pictures of the run
    starcrash b2pos FILE [-o pos.sph]                        relaxed dump -> pos.sph
    starcrash gw DIR [--axis z]                              GW waveforms and luminosity (PNG)
    starcrash remnant DIR [--plot OUT.png] [--json]          bound/ejected mass, remnant per dump

Errors in the inputs are reported as one line naming the file and the field, with exit code
2, before any file is written. A run stopped by Ctrl-C (or SIGTERM / SIGUSR1) writes
restart.sph and exits with 128 + the signal number (130 for Ctrl-C).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

from . import inputs, variables
from . import io as scio

__all__ = ["CliError", "build_parser", "main"]

_EPILOG_RUN = """\
Under MPI: mpirun -n 4 starcrash run DIR. To stop such a run cleanly, send SIGUSR1 to mpirun
(kill -USR1 PID; mpirun forwards it to every rank), or start it with
`mpirun --mca odls_base_sigkill_timeout 60 ...` so that a Ctrl-C (which mpirun turns into
SIGTERM, then SIGKILL after 1 s by default) leaves the ranks time to write restart.sph.
"""


class CliError(ValueError):
    """A refusal of the command line (exit code 2)."""


def _err(msg: str) -> None:
    print(f"starcrash: error: {msg}", file=sys.stderr)


def _warn(msg: str) -> None:
    print(f"starcrash: warning: {msg}", file=sys.stderr)


# ---------------------------------------------------------------------------------------------
# run
# ---------------------------------------------------------------------------------------------


def _cmd_run(args: argparse.Namespace) -> int:
    from mpi4py import MPI

    from . import driver

    rank = MPI.COMM_WORLD.Get_rank()
    if args.progress_every < 1:
        if rank == 0:
            _err(f"--progress-every {args.progress_every} must be >= 1")
        return 2

    def show(p: driver.Progress) -> None:
        print(p.format(), flush=True)

    try:
        summary = driver.run(
            args.directory,
            quiet=not args.verbose,
            progress=None if args.verbose else show,
            progress_every=args.progress_every,
            hdf5=args.hdf5,
            warn=_warn,
            timing=not args.no_timing,
            info=None if args.verbose else (lambda line: print(line, flush=True)),
        )
    except driver.RunInterrupted as exc:
        if rank == 0:
            print(f"starcrash: {exc}", file=sys.stderr, flush=True)
            print(f"starcrash: to continue: starcrash run {args.directory}", file=sys.stderr,
                  flush=True)
        return exc.exit_code
    except (inputs.InputError, scio.DumpError, driver.RunError, OSError) as exc:
        if rank == 0:
            _err(str(exc))
        return 2
    if rank == 0:
        print(summary.format(), flush=True)
    return 0


# ---------------------------------------------------------------------------------------------
# info
# ---------------------------------------------------------------------------------------------


def _load_any(path: str) -> tuple[str, object]:
    """('dump', Dump) for a legacy dump or a StarCrash HDF5 snapshot, ('pos', Pos) for pos.sph."""
    p = Path(path)
    if not p.exists():
        raise CliError(f"{p}: no such file")
    with open(p, "rb") as fh:
        head = fh.read(8)
    if head.startswith(b"\x89HDF\r\n\x1a\n"):
        from . import hdf5

        return "hdf5", hdf5.hdf5_to_dump(p)
    try:
        return "dump", scio.read_dump(p)
    except scio.DumpError as exc:
        if all(32 <= b < 127 or b in (9, 10, 13) for b in head):
            try:
                return "pos", scio.read_pos(p)
            except scio.PosError as pexc:
                raise CliError(f"{pexc} (and not a binary dump either)") from None
        raise CliError(str(exc)) from None


def _range(a: np.ndarray) -> str:
    return f"[{np.min(a):.4g}, {np.max(a):.4g}]"


def _info_dump(name: str, what: str, d: scio.Dump) -> list[str]:
    m = np.asarray(d.am)
    pos = d.pos
    mt = float(m.sum())
    com = (pos * m[:, None]).sum(axis=0) / mt
    vcom = (d.vel * m[:, None]).sum(axis=0) / mt
    r = np.sqrt(((pos - com) ** 2).sum(axis=1))
    single = d.nleft == d.n
    layout = f"{d.realsize}-byte reals, {'little' if d.byteorder == '<' else 'big'}-endian"
    kind = "StarCrash dump" if what == "dump" else "StarCrash HDF5 snapshot (GADGET layout)"
    lines = [f"{name}: {kind}, {layout}",
             f"  t = {d.t:.6g}   NIT = {d.nit}   NOUT = {d.nout}   N = {d.n}   NLEFT = {d.nleft}"
             f" ({'single star' if single else 'binary'})"]
    if single:
        lines.append(f"  mass: total {mt:.6g}   particle masses {_range(m)}")
    else:
        lines.append(f"  mass: total {mt:.6g}, star 1 {m[:d.nleft].sum():.6g}, star 2 "
                     f"{m[d.nleft:].sum():.6g}   particle masses {_range(m)}")
    lines.append(f"  centre of mass ({com[0]:.4g}, {com[1]:.4g}, {com[2]:.4g}),  velocity "
                 f"({vcom[0]:.3g}, {vcom[1]:.3g}, {vcom[2]:.3g})")
    w = 0.5 * float(np.sum(m * np.asarray(d.grpot)))
    v2 = ((d.vel - vcom) ** 2).sum(axis=1)
    ekin = 0.5 * float(np.sum(m * v2))
    from . import analysis

    gm1 = d.gam - 1.0
    if d.nintvar == 2 or gm1:
        u = float(np.sum(m * d.u))
        # 3 int P dV with the dump's own equation of state (gas + radiation for NEOS = 1)
        pv = float(np.sum(m * analysis.dump_pressure(d) / np.asarray(d.rho)))
    else:
        u = pv = 0.0
    if len(d.ptmass):
        pm = d.ptmass
        ekin += 0.5 * float(np.sum(pm[:, 0] * ((pm[:, 4:7] - vcom) ** 2).sum(axis=1)))
    e = w + ekin + u
    vir = (3 * pv + w + 2 * ekin) / abs(w) if w else float("nan")
    lines.append(f"  energies: W = {w:.6g}  T = {ekin:.4g} (leapfrog v, COM frame)  U = {u:.6g}"
                 f"  E = {e:.6g}  virial ratio {vir:.2e}")
    if d.has_physics_record:
        units = analysis.CodeUnits(d.munit, d.runit)
        what = {1: "the entropic variable A", 2: "the specific internal energy u"}[d.nintvar]
        eos = {0: "P = A rho^GAM" if d.nintvar == 1 else "P = (GAM-1) rho u",
               1: "ideal gas + radiation"}[d.neos]
        lines.append(f"  physics: NEOS = {d.neos} ({eos}), NINTVAR = {d.nintvar} (A holds {what})"
                     f", {len(d.ptmass)} point mass(es)")
        lines.append(f"  units: MUNIT = {d.munit:.6g} g ({d.munit / 1.9891e33:.6g} Msun), RUNIT = "
                     f"{d.runit:.6g} cm ({d.runit / 6.9599e10:.6g} Rsun), time "
                     f"{units.time:.6g} s; t = {d.t * units.time:.6g} s, E = "
                     f"{e * units.energy * d.munit:.6g} erg, rho_max = "
                     f"{float(np.max(d.rho)) * units.density:.6g} g/cm^3")
        if d.neos == 1:
            lines.append(f"  mean molecular weight {_range(d.molweight)}")
        for k, row in enumerate(d.ptmass):
            lines.append(f"  point mass {k + 1}: m = {row[0]:.6g} at ({row[1]:.4g}, {row[2]:.4g}, "
                         f"{row[3]:.4g}), v = ({row[4]:.3g}, {row[5]:.3g}, {row[6]:.3g}), h = "
                         f"{row[7]:.4g}")
    lines.append(f"  extent: x {_range(d.x)}  y {_range(d.y)}  z {_range(d.z)}  r_max from COM "
                 f"{r.max():.4g}")
    ih = int(np.argmax(d.rho))
    lines.append(f"  h: {_range(d.hp)} (median {np.median(d.hp):.4g})   rho: {_range(d.rho)}, max "
                 f"at ({d.x[ih]:.3g}, {d.y[ih]:.3g}, {d.z[ih]:.3g})   A: {_range(d.a)}")
    if d.ngr == 1:
        grid = (f"NGR = 1 box x [{d.xgrmin:g}, {d.xgrmax:g}] y [{d.ygrmin:g}, {d.ygrmax:g}] "
                f"z [{d.zgrmin:g}, {d.zgrmax:g}]")
    else:
        grid = f"NGR = {d.ngr}"
    lines.append(f"  run: GAM = {d.gam:g}  NNOPT = {d.nnopt}  NAV = {d.nav}  {grid}  NRELAX = "
                 f"{d.nrelax}  TF = {d.tf:g}  DTOUT = {d.dtout:g}")
    return lines


def _formulation_line(folder: Path, nav: int | None = None) -> str:
    """``formulation: ...`` of the run whose sph.input is in ``folder`` (NGRADH and NKERNEL
    are not in a dump: they come from sph.input; ``nav``, a dump's NAV, replaces its NAV)."""
    sph = folder / "sph.input"
    if not sph.is_file():
        return ("formulation: unknown (a dump does not record NGRADH and NKERNEL, and no "
                "sph.input is beside it)")
    try:
        run = inputs.read_input(sph, check=False)
    except inputs.InputError as exc:
        return f"formulation: unknown ({exc})"
    text = variables.formulation(run.ngradh, run.nkernel, run.nav if nav is None else nav)
    return f"formulation: {text}"


def _info_folder(name: str, folder: Path) -> list[str]:
    """``starcrash info DIR``: what the run folder starts from, its formulation and its dumps."""
    from .driver import _group_files

    lines = [f"{name}: run folder"]
    if (folder / "restart.sph").is_file():
        lines.append("  start: continues from restart.sph")
    elif (folder / "sph.init").is_file():
        try:
            code = inputs.read_init(folder / "sph.init", check_files=False)
            lines.append(f"  start: a new run of INAME '{code}' (sph.init)")
        except inputs.InputError as exc:
            lines.append(f"  start: unknown ({exc})")
    else:
        lines.append("  start: no sph.init and no restart.sph")
    lines.append(f"  {_formulation_line(folder)}")
    dumps = [e.name for e in scio.iter_dumps(folder)]
    if (folder / "restart.sph").is_file():
        dumps.append("restart.sph")
    lines.append(f"  dumps: {', '.join(_group_files(dumps)) if dumps else 'none'}")
    return lines


def _info_pos(name: str, p: scio.Pos) -> list[str]:
    m = p.am
    com = (p.pos * m[:, None]).sum(axis=0) / m.sum()
    r = np.sqrt(((p.pos - com) ** 2).sum(axis=1))
    return [f"{name}: relaxed star (pos.sph format)",
            f"  N = {p.n}   NNOPT = {p.nnopt}   GAM = {p.gam:g}   HMIN = {p.hmin:g}   HMAX = "
            f"{p.hmax:g}",
            f"  mass {m.sum():.6g}   particle masses {_range(m)}   radius (max from COM) "
            f"{r.max():.4g}",
            f"  h: {_range(p.hp)}   rho: {_range(p.rho)}   A: {_range(p.a)}"]


def _cmd_info(args: argparse.Namespace) -> int:
    status = 0
    for f in args.files:
        if Path(f).is_dir():
            print("\n".join(_info_folder(f, Path(f))))
            continue
        try:
            what, obj = _load_any(f)
        except (CliError, ValueError) as exc:
            _err(str(exc))
            status = 2
            continue
        if what == "pos":
            lines = _info_pos(f, obj)
        else:
            lines = _info_dump(f, what, obj)
            lines.append(f"  {_formulation_line(Path(f).parent, obj.nav)}")
        print("\n".join(lines))
    return status


# ---------------------------------------------------------------------------------------------
# convert, b2pos
# ---------------------------------------------------------------------------------------------


def _sph_name_for(hdf5_path: Path) -> Path:
    import re

    m = re.fullmatch(r"snapshot_(\d+)\.hdf5", hdf5_path.name)
    if m:
        return hdf5_path.with_name(f"out{m.group(1)}.sph")
    return hdf5_path.with_suffix(".sph")


def _check_target(target: Path, force: bool) -> None:
    if target.exists() and not force:
        raise CliError(f"{target}: already exists (use --force to overwrite)")


def _cmd_convert(args: argparse.Namespace) -> int:
    from . import hdf5

    if args.output is not None and len(args.files) != 1:
        raise CliError("-o/--output needs exactly one input file")
    jobs = []
    for f in args.files:
        src = Path(f)
        if not src.exists():
            raise CliError(f"{src}: no such file")
        is_h5 = open(src, "rb").read(8).startswith(b"\x89HDF\r\n\x1a\n")
        if args.to == "hdf5":
            if is_h5:
                raise CliError(f"{src}: already an HDF5 file (use --to sph to convert it back)")
            target = Path(args.output) if args.output else hdf5.hdf5_name_for(src)
        else:
            if not is_h5:
                raise CliError(f"{src}: not an HDF5 file (use --to hdf5 for a legacy dump)")
            target = Path(args.output) if args.output else _sph_name_for(src)
        _check_target(target, args.force)
        jobs.append((src, target))
    for src, target in jobs:   # every input checked before anything is written
        target.parent.mkdir(parents=True, exist_ok=True)
        if args.to == "hdf5":
            hdf5.dump_to_hdf5(scio.read_dump(src), target)
        else:
            d = hdf5.hdf5_to_dump(src)
            scio.write_dump(target, d)
        print(f"{src} -> {target}")
    return 0


def _cmd_b2pos(args: argparse.Namespace) -> int:
    src = Path(args.file)
    target = Path(args.output)
    _check_target(target, args.force)
    d = scio.read_dump(src)
    if d.nleft != d.n:
        _warn(f"{src}: a binary (NLEFT={d.nleft} < N={d.n}); pos.sph gets all {d.n} particles")
    p = scio.dump_to_pos(d)
    target.parent.mkdir(parents=True, exist_ok=True)
    scio.write_pos(target, p)
    phys = scio.write_pos_physics(target, d)
    print(f"{src} -> {target}: N = {p.n}, NNOPT = {p.nnopt}, GAM = {p.gam:g}, mass "
          f"{p.total_mass:.6g}, t = {d.t:.6g}")
    if phys is not None:
        what = "u" if d.nintvar == 2 else "A"
        print(f"  and {phys}: NEOS = {d.neos}, NINTVAR = {d.nintvar} (the A column holds "
              f"{what}){', the mean molecular weights' if d.neos == 1 else ''}"
              f"{f', {len(d.ptmass)} point mass(es)' if len(d.ptmass) else ''}")
    return 0


# ---------------------------------------------------------------------------------------------
# plot
# ---------------------------------------------------------------------------------------------


def _cmd_plot(args: argparse.Namespace) -> int:
    from . import plot

    if args.npix < 16:
        raise CliError(f"--npix {args.npix} must be >= 16")
    written, notes = plot.plot_directory(args.directory, out_dir=args.output, dump=args.dump,
                                         all_files=args.all, npix=args.npix)
    for p in written:
        print(f"wrote {p}")
    for n in notes:
        print(f"  ({n})")
    return 0


def _cmd_gw(args: argparse.Namespace) -> int:
    from . import gw

    try:
        res = gw.analyse_directory(args.directory, out=args.output, direction=args.axis,
                                   mass=args.mass, sol=args.sol)
    except gw.GWError as exc:
        raise CliError(str(exc)) from None
    print(f"{res.gwdata}: {res.rows} rows, t = {res.t0:g} .. {res.t1:g}; observer on "
          f"{res.direction}, M = {res.mass:g}, c = {res.sol:g}")
    print(f"  max |h| r c^2/(G M) = {res.hmax:.4e}; mean GW luminosity = {res.lmean:.4e}")
    print(f"wrote {res.png}")
    return 0


# ---------------------------------------------------------------------------------------------
# remnant
# ---------------------------------------------------------------------------------------------


def _remnant_table(h) -> list[str]:
    """The per-dump table of ``starcrash remnant`` (code units)."""
    lines = [f"{'dump':<14}{'t':>12}{'M_bound':>14}{'M_unbound':>14}{'M_remnant':>14}"
             f"{'R90':>12}{'|J|':>13}"]
    for i, f in enumerate(h.files):
        note = "" if h.converged[i] else f"  (not converged in {h.iterations[i]} passes)"
        lines.append(f"{Path(f).name:<14}{h.t[i]:>12.6g}{h.bound_mass[i]:>14.7g}"
                     f"{h.unbound_mass[i]:>14.7g}{h.remnant_mass[i]:>14.7g}{h.r90[i]:>12.5g}"
                     f"{h.spin[i]:>13.5g}{note}")
    return lines


def _cmd_remnant(args: argparse.Namespace) -> int:
    import json

    from . import analysis

    if args.max_iter < 1:
        raise CliError(f"--max-iter {args.max_iter} must be >= 1")
    try:
        h = analysis.remnant_history(args.directory, max_iter=args.max_iter)
    except analysis.RemnantError as exc:
        raise CliError(str(exc)) from None
    if args.json:
        print(json.dumps(h.as_dict(), indent=1, allow_nan=False))
    else:
        print(f"{args.directory}: {len(h.files)} dumps; bound/unbound = gas bound to the "
              f"remnant / ejected, M_remnant = bound gas + bound point masses (code units, "
              f"G = 1)")
        if h.munit > 0 and h.runit > 0:
            print(f"  units: mass {h.munit:.6g} g, length {h.runit:.6g} cm")
        print("\n".join(_remnant_table(h)))
    if args.plot is not None:
        from . import plot

        out = plot.plot_remnant(args.directory, args.plot, history=h)
        # with --json stdout is the JSON document alone
        print(f"wrote {out}", file=sys.stderr if args.json else sys.stdout)
    if not np.all(h.converged):
        _warn(f"the bound set of {int(np.sum(~h.converged))} dump(s) did not converge in "
              f"--max-iter {args.max_iter} passes")
    return 0


# ---------------------------------------------------------------------------------------------
# init
# ---------------------------------------------------------------------------------------------

_INIT_OPTIONS: tuple[tuple[str, type, str], ...] = (
    ("n", int, "requested particle count N (lattice setups keep about 0.49 N per star; erg: "
     "about N, default 20000)"),
    ("nnopt", int, "target neighbour count, self included (default from the particle count)"),
    ("gam", float, "adiabatic index GAM (default 2: n = 1 polytrope; erg with --neos 0: 5/3)"),
    ("amns", float, "mass of the (primary) star (default 1)"),
    ("rns", float, "radius of the (primary) star (default 1)"),
    ("tf", float, "end time (default 10 t_dyn when relaxing, 20 t_dyn otherwise; erg: 5 t_dyn)"),
    ("dtout", float, "time between outNNN.sph dumps (default TF/10; erg: TF/5)"),
    ("nrelax", int, "single stars: 1 relax with drag (default), 0 dynamics"),
    ("trelax", float, "drag time scale (default t_dyn = sqrt(R^3/M); erg: t_dyn/2)"),
    ("treloff", float, "time relaxation is switched off (default TF + 0.05: the whole run)"),
    ("sep0", float, "binaries: initial separation (default 3 R; 3.5 R hyperbolic)"),
    ("qdar", float, "unequal-mass setups: mass ratio M2/M1 <= 1 (default 0.5)"),
    ("rp", float, "hyperbolic: periastron distance (default 0.5 R)"),
    ("vpeak", float, "hyperbolic: relative speed at infinity (default 0.3 sqrt(M/R))"),
    ("e0", float, "hyperbolic: the Kepler orbit of periastron RP and eccentricity E0 >= 0 "
     "instead (< 1 bound, 1 parabolic; no --vpeak; the start is chosen unless --sep0)"),
    ("nav", int, "artificial viscosity 0-4 (default 0 while relaxing, else 4 = Monaghan with "
     "the Cullen-Dehnen switch; 2 = Monaghan with --legacy)"),
    ("alpha", float, "AV alpha (NAV=4: its maximum)"),
    ("beta", float, "AV beta"),
    ("eta2", float, "AV eta^2"),
    ("ngr", int, "gravity mode (default 1 = fixed box; 2 for hyperbolic runs and erg)"),
    ("hmin", float, "lower clamp on h (<= 0: off, default)"),
    ("hmax", float, "upper clamp on h (default R; erg: off)"),
    ("ngravrad", int, "1 = radiation reaction (dynamical runs only)"),
    ("sol", float, "speed of light in code units (default 1000)"),
    ("ngrav", int, "gravity grid nodes per dimension (default 64)"),
    ("nnmax", int, "neighbour count above which NENE warns (default 300; 200 with --legacy)"),
    ("dumpbytes", int, "REAL size of dumps: 4 (legacy, default) or 8 (exact restarts)"),
    ("ndensplot", int, "DENSPLOT grid densNNNN.dat every K iterations (default 0: off)"),
    ("ngradh", int, "hydrodynamics: 1 variational grad-h SPH (default), 0 StarCrash 1.0"),
    ("nkernel", int, "kernel: 2 Wendland C4 (default), 1 Wendland C6, 0 cubic spline"),
    ("neos", int, "erg: equation of state, 1 ideal gas + radiation (default), 0 P = (GAM-1) rho u"),
    ("densityexponent", float, "erg: particle number density ~ rho^DENSITYEXPONENT, in (0, 1] "
     "(default 0.5; 1: equal masses)"),
    ("mco", float, "erg: core point mass replacing the profile's innermost MCO [MUNIT] (default "
     "0: none; needs --hco)"),
    ("hco", float, "erg: softening length of the core point mass [RUNIT], > 0 with --mco"),
    ("munit", float, "erg: the code's mass unit [g] (default 1 Msun = 1.9891e33)"),
    ("runit", float, "erg: the code's length unit [cm] (default 1 Rsun = 6.9599e10)"),
)


def _cmd_init(args: argparse.Namespace) -> int:
    from . import setup_dialog as sd

    choices: dict[str, object] = {}
    for name, _, _ in _INIT_OPTIONS:
        v = getattr(args, name)
        if v is not None:
            choices[name] = v
    if args.box is not None:
        if len(args.box) not in (1, 3):
            raise CliError(f"--box takes one half-width L or three LX LY LZ, got {len(args.box)}"
                           f" values")
        choices["box"] = args.box
    for name in ("pos", "pos2", "profile"):
        if getattr(args, name) is not None:
            choices[name] = getattr(args, name)
    for name in ("axes1", "axes2"):
        if getattr(args, name) is not None:
            choices[name] = tuple(getattr(args, name))
    if args.legacy:
        choices["legacy"] = True
    folder = Path(args.directory)
    iname = args.setup.lower() if args.setup else None
    if iname is not None and iname not in sd.SETUPS:
        raise CliError(f"unknown setup '{iname}' (known: {', '.join(sd.SETUPS)})")
    if args.interactive:
        iname, choices = sd.ask(iname, choices, folder)
    elif iname is None:
        raise CliError("give --setup NAME (one of " + ", ".join(sd.SETUPS)
                       + ") or --interactive")
    result = sd.build_setup(iname, choices, folder)
    written = sd.write_setup(folder, result, force=args.force)
    print(sd.summary(result, folder, written))
    if (folder / "restart.sph").exists():
        _warn(f"{folder / 'restart.sph'} exists: `starcrash run` would continue from it instead "
              f"of building the new setup (remove it to start afresh)")
    return 0


# ---------------------------------------------------------------------------------------------
# parser
# ---------------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``starcrash`` command."""
    p = argparse.ArgumentParser(
        prog="starcrash",
        description="StarCrash SPH: set up, run, inspect, convert and plot smoothed-particle "
                    "calculations of stars and stellar collisions (StarCrash 1.0 inputs and "
                    "files; code units with G = 1).",
        epilog="Run `starcrash COMMAND --help` for the options of one command.")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    i = sub.add_parser("init", help="write sph.input and sph.init for a new run",
                       description="Write sph.input, sph.init (and axes1.sph/axes2.sph for the "
                       "irrotational setups, a copy of the MESA profile for erg) into DIR, "
                       "from options or --interactive questions."
                       " Unset values get defaults suited to the setup; the chosen values are "
                       "summarised. Unknown or contradictory choices are refused (exit 2). New "
                       "runs get the modern formulation: variational grad-h SPH (NGRADH=1), the "
                       "Wendland C4 kernel (NKERNEL=2) with NNOPT=100, and the Cullen-Dehnen AV "
                       "switch (NAV=4) where there is a dynamical phase; --legacy writes "
                       "StarCrash 1.0's choices instead.")
    i.add_argument("directory", metavar="DIR", help="run folder (created if missing)")
    i.add_argument("--setup", metavar="NAME", help="INAME: 1es, 1em (single stars), 2cs, 2cm, "
                   "2cr, 2qs, 2qm, 2qr (corotating binaries), 2i1, 2iq (irrotational), hy1, "
                   "hyq (hyperbolic), erg (a star from a MESA profile: --profile)")
    i.add_argument("--interactive", action="store_true",
                   help="ask for the values the setup needs (Enter keeps the default)")
    i.add_argument("--force", action="store_true", help="overwrite existing input files")
    i.add_argument("--legacy", action="store_true",
                   help="StarCrash 1.0's formulation: NGRADH=0, cubic spline, NNOPT from the "
                   "particle count, Monaghan AV (NAV=2) (exactly what init wrote before the "
                   "modern default)")
    for name, typ, helptext in _INIT_OPTIONS:
        i.add_argument(f"--{name}", type=typ, metavar=name.upper(), help=helptext)
    i.add_argument("--box", type=float, nargs="+", metavar="L",
                   help="NGR=1 gravity box: half-width L of a cube, or LX LY LZ")
    i.add_argument("--pos", metavar="FILE", help="relaxed star 1 (pos.sph) for 2cr/2qr/2i1/2iq/"
                   "hy1/hyq (default DIR/pos.sph; copied into DIR)")
    i.add_argument("--pos2", metavar="FILE", help="relaxed star 2 (pos2.sph) for 2qr/2iq/hyq")
    i.add_argument("--profile", metavar="FILE", help="erg: the MESA profile (profileN.data) of "
                   "the star (copied into DIR; PROFILEFILE = its name)")
    i.add_argument("--axes1", type=float, nargs=3, metavar=("A1", "A2", "A3"),
                   help="axis ratios of star 1 for 2i1/2iq (default 1 1 1)")
    i.add_argument("--axes2", type=float, nargs=3, metavar=("B1", "B2", "B3"),
                   help="axis ratios of star 2 for 2iq (default 1 1 1)")
    i.set_defaults(func=_cmd_init)

    r = sub.add_parser("run", help="run the calculation in a folder (also under mpirun)",
                       description="Validate DIR (sph.input, sph.init or restart.sph, the files "
                       "the setup reads, NNOPT, the gravity box), then run it with a progress "
                       "line every K iterations and a summary at the end. Ctrl-C stops after "
                       "the current iteration and writes restart.sph (exit code 130); running "
                       "again continues from it.", epilog=_EPILOG_RUN,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    r.add_argument("directory", metavar="DIR", help="run folder")
    r.add_argument("-v", "--verbose", action="store_true",
                   help="print the original per-iteration log instead of progress lines")
    r.add_argument("--progress-every", type=int, default=10, metavar="K",
                   help="progress line every K iterations (default 10)")
    r.add_argument("--hdf5", action="store_true",
                   help="also write snapshot_NNN.hdf5 (GADGET layout) beside every outNNN.sph")
    r.add_argument("--no-timing", action="store_true",
                   help="do not print the table of wall seconds by phase (NENE, RHOS, hydro, "
                   "QGRAV, I/O, comm) after each outNNN.sph and at the end")
    r.set_defaults(func=_cmd_run)

    f = sub.add_parser("info", help="summarise dumps, HDF5 snapshots, pos.sph files or run "
                       "folders",
                       description="Time, N, NLEFT, masses, centre of mass, energies, extent, h "
                       "and density ranges of each FILE (outNNN.sph, restart.sph, "
                       "snapshot_NNN.hdf5, pos.sph), and the formulation of its run (NGRADH, "
                       "NKERNEL from the sph.input beside it, NAV from the dump); for a run "
                       "folder DIR, how it starts, its formulation and its dumps.")
    f.add_argument("files", nargs="+", metavar="FILE|DIR")
    f.set_defaults(func=_cmd_info)

    c = sub.add_parser("convert", help="legacy dump <-> GADGET/SWIFT-layout HDF5 snapshot",
                       description="--to hdf5: outNNN.sph -> snapshot_NNN.hdf5, readable by "
                       "yt.load() and pynbody.load(). --to sph: back to the legacy dump, bit "
                       "for bit. Existing outputs are refused unless --force.")
    c.add_argument("files", nargs="+", metavar="FILE")
    c.add_argument("--to", required=True, choices=("hdf5", "sph"), help="target format")
    c.add_argument("-o", "--output", metavar="OUT", help="output file (one input only)")
    c.add_argument("--force", action="store_true", help="overwrite existing outputs")
    c.set_defaults(func=_cmd_convert)

    pl = sub.add_parser("plot", help="PNG pictures of a run folder",
                        description="Energy history, column-density maps and (single stars) the"
                        " radial profile against Lane-Emden of the last dump, the binary "
                        "separation (biout.sph) and the last DENSPLOT grid, as PNGs in "
                        "DIR/plots (or -o).")
    pl.add_argument("directory", metavar="DIR")
    pl.add_argument("-o", "--output", metavar="OUTDIR", help="folder for the PNGs")
    pl.add_argument("--dump", metavar="FILE", help="map this dump instead of the last outNNN.sph")
    pl.add_argument("--all", action="store_true", help="every dump and every DENSPLOT grid")
    pl.add_argument("--npix", type=int, default=256, help="pixels per side of the maps")
    pl.set_defaults(func=_cmd_plot)

    b = sub.add_parser("b2pos", help="relaxed dump -> pos.sph (input of 2cr, 2i1, hy1, ...)",
                       description="bin2pos of StarCrash 1.0 (spec §10.9) with the header read "
                       "fixed: x, y, z, m, h, rho, A of every particle and N, NNOPT, HMIN, HMAX,"
                       " GAM, TRELAX.")
    b.add_argument("file", metavar="FILE", help="a dump (outNNN.sph or restart.sph)")
    b.add_argument("-o", "--output", default="pos.sph", metavar="OUT",
                   help="output file (default pos.sph; pos2.sph for star 2)")
    b.add_argument("--force", action="store_true", help="overwrite an existing output")
    b.set_defaults(func=_cmd_b2pos)

    g = sub.add_parser("gw", help="GW waveforms h+, hx and luminosity from gwdata.sph (PNG)",
                       description="Quadrupole waveforms r h c^2/(G M) for an observer on an "
                       "axis and the GW luminosity L = (1/5c^5) sum (d^3Q/dt^3)^2 from "
                       "DIR/gwdata.sph, plotted into DIR/gw.png (or -o). M comes from the "
                       "newest dump, c from SOL in sph.input, unless given.")
    g.add_argument("directory", metavar="DIR")
    g.add_argument("-o", "--output", metavar="PNG", help="output PNG (default DIR/gw.png)")
    g.add_argument("--axis", default="z", choices=["x", "y", "z", "-x", "-y", "-z"],
                   help="observer direction (default z: face-on for an orbit in the x-y plane)")
    g.add_argument("--mass", type=float, help="total mass M (default: from the newest dump)")
    g.add_argument("--sol", type=float, help="speed of light c (default: SOL of sph.input)")
    g.set_defaults(func=_cmd_gw)

    rm = sub.add_parser("remnant", help="bound and unbound (ejected) mass, the remnant per dump",
                        description="For every outNNN.sph of DIR: the gas bound to the remnant "
                        "and the ejecta (energy 0.5|v - v_cm|^2 + phi + u >= 0 in the rest "
                        "frame of the bound material, iterated until the bound set stops "
                        "changing), the remnant mass (bound gas + bound point masses), the "
                        "radius R90 holding 90% of it and its spin |J|, as a table (code "
                        "units). Writes no file unless --plot.")
    rm.add_argument("directory", metavar="DIR", help="run folder with outNNN.sph dumps")
    rm.add_argument("--plot", metavar="OUT.png", help="also draw bound and unbound mass against "
                    "time into this PNG")
    rm.add_argument("--json", action="store_true", help="print the table as JSON instead")
    rm.add_argument("--max-iter", type=int, default=100, metavar="K",
                    help="cap on the passes of the bound-set iteration (default 100)")
    rm.set_defaults(func=_cmd_remnant)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``starcrash`` command; returns the exit status."""
    from . import setup_dialog

    args = build_parser().parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        return int(func(args))
    except KeyboardInterrupt:
        print("\nstarcrash: interrupted", file=sys.stderr)
        return 130
    except (CliError, inputs.InputError, scio.DumpError, scio.PosError, scio.HistoryError,
            setup_dialog.SetupError) as exc:
        _err(str(exc))
        return 2
    except Exception as exc:
        from .driver import RunError
        from .hdf5 import HDF5Error
        from .plot import PlotError

        if isinstance(exc, (RunError, HDF5Error, PlotError, OSError)):
            _err(str(exc))
            return 2
        raise


if __name__ == "__main__":
    sys.exit(main())
