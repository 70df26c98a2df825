"""PNG pictures of a StarCrash run (matplotlib, Agg; no display needed).

* :func:`plot_energy` -- energy.sph: W, T, U and E against time, and the relative change of E.
* :func:`plot_density_map` -- a dump's column density (SPH kernel, :func:`analysis.sph_map`)
  seen along z and along y.
* :func:`plot_profile` -- a single star's SPH densities against radius, with the Lane-Emden
  polytrope of the same GAM, mass and radius.
* :func:`plot_separation` -- biout.sph: binary separation r12 and orbital angle against time.
* :func:`plot_densplot` -- a DENSPLOT grid densNNNN.dat (spec §10.8): slices z = 0 and y = 0.
* :func:`plot_remnant` -- bound and unbound (ejected) mass of the outNNN.sph dumps against
  time (``starcrash remnant DIR --plot OUT.png``).
* :func:`plot_directory` -- all of these for a run folder (``starcrash plot DIR``).

Every picture has a fixed size in pixels (:data:`FIGURE_PIXELS`), whatever its content. Code
units (G = 1) on every axis.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Union

import numpy as np
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure

from . import analysis
from . import io as scio

PathLike = Union[str, "os.PathLike[str]"]

__all__ = [
    "DPI",
    "FIGURE_PIXELS",
    "PlotError",
    "plot_densplot",
    "plot_density_map",
    "plot_directory",
    "plot_energy",
    "plot_profile",
    "plot_remnant",
    "plot_separation",
]

#: Resolution of every PNG [dots per inch].
DPI = 100
#: (width, height) in pixels of each kind of picture.
FIGURE_PIXELS: dict[str, tuple[int, int]] = {
    "energy": (900, 700),
    "density_map": (1200, 560),
    "profile": (800, 600),
    "separation": (900, 700),
    "densplot": (1200, 560),
    "remnant": (900, 600),
    "mesa": (1200, 520),
}


class PlotError(ValueError):
    """Nothing to plot (missing or empty file); the message names the file."""


def _figure(kind: str) -> Figure:
    w, h = FIGURE_PIXELS[kind]
    return Figure(figsize=(w / DPI, h / DPI), dpi=DPI, layout="constrained")


def _save(fig: Figure, out: PathLike) -> Path:
    path = Path(os.fspath(out))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, format="png")
    return path


def _read_run_input(folder: Path):
    """sph.input of the run folder, or None when missing or unreadable (plots still work)."""
    from . import inputs

    try:
        return inputs.read_input(folder / "sph.input", check=False)
    except (inputs.InputError, OSError):
        return None


# ---------------------------------------------------------------------------------------------


def plot_energy(energy_path: PathLike, out: PathLike, treloff: float | None = None) -> Path:
    """Energy history from energy.sph (spec §10.2): top W, T, U, E; bottom (E - E0)/|E0|.

    With ``treloff`` (the end of a relaxation phase) E0 is the first E at t >= TRELOFF and the
    relaxation phase is shaded; otherwise E0 is the first row.
    """
    p = Path(os.fspath(energy_path))
    try:
        h = scio.read_energy(p)
    except scio.HistoryError as exc:
        raise PlotError(str(exc)) from None
    if len(h) == 0:
        raise PlotError(f"{p}: empty, no energy history to plot")
    t = np.asarray(h.t)
    fig = _figure("energy")
    ax1, ax2 = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    ax1.plot(t, h.epot, label="W (potential)")
    ax1.plot(t, h.ekin, label="T (kinetic)")
    ax1.plot(t, h.eint, label="U (internal)")
    ax1.plot(t, h.etot, "k", lw=2, label="E = W + T + U")
    ax1.set_ylabel("energy [code units]")
    ax1.legend(loc="best", fontsize=9)
    ax1.grid(alpha=0.3)
    ax1.set_title(f"Energy history ({p.name})")
    sel = np.ones(t.size, dtype=bool)
    label = "(E - E0)/|E0|"
    if treloff is not None and t[0] < treloff:
        for ax in (ax1, ax2):
            ax.axvspan(t[0], min(treloff, t[-1]), color="0.88", zorder=0)
        ax1.text(0.01, 0.02, "relaxation (drag on: E not conserved)", transform=ax1.transAxes,
                 fontsize=9, color="0.35")
        if np.any(t >= treloff):
            sel = t >= treloff
            label = "(E - E0)/|E0|, E0 at TRELOFF"
    etot = np.asarray(h.etot)
    e0 = float(etot[sel][0])
    rel = (etot[sel] - e0) / abs(e0) if e0 != 0 else etot[sel] - e0
    ax2.plot(t[sel], rel, "k")
    ax2.set_ylabel(label)
    ax2.ticklabel_format(axis="y", style="sci", scilimits=(-3, 3))
    ax2.set_xlabel("t [code units]")
    ax2.grid(alpha=0.3)
    return _save(fig, out)


def _map_half_width(pos: np.ndarray, h: np.ndarray, centre: np.ndarray) -> float:
    d = np.abs(pos - centre).max(axis=1) + 2.0 * h
    return float(np.percentile(d, 99.5)) * 1.08


def plot_density_map(dump: scio.Dump | PathLike, out: PathLike, npix: int = 256,
                     half_width: float | None = None, name: str = "") -> Path:
    """Column density of a dump (SPH kernel projection) along z (x-y plane) and along y (x-z),
    log colour scale, centred on the centre of mass; ``half_width`` defaults to the extent of
    99.5% of the particles."""
    d = dump if isinstance(dump, scio.Dump) else scio.read_dump(dump)
    if not isinstance(dump, scio.Dump):
        name = name or Path(os.fspath(dump)).name
    pos, m, h = d.pos, np.asarray(d.am), np.asarray(d.hp)
    c = analysis.centre_of_mass(pos, m)
    hw = _map_half_width(pos, h, c) if half_width is None else float(half_width)
    fig = _figure("density_map")
    axs = fig.subplots(1, 2)
    maps = [analysis.sph_map(pos, m, h, kind="column", axes=ax, centre=(c[i], c[j]),
                             half_width=hw, npix=npix)
            for ax, (i, j) in ((("x", "y"), (0, 1)), (("x", "z"), (0, 2)))]
    vmax = max(float(mp.values.max()) for mp in maps)
    vmin = vmax * 1e-3 if vmax > 0 else 1e-30
    for ax, mp in zip(axs, maps, strict=True):
        img = ax.imshow(np.maximum(mp.values, vmin), origin="lower", extent=mp.extent,
                        cmap="inferno", norm=LogNorm(vmin=vmin, vmax=max(vmax, vmin * 10)),
                        interpolation="nearest")
        ax.set_xlabel(f"{mp.axes[0]} [code units]")
        ax.set_ylabel(f"{mp.axes[1]} [code units]")
        ax.set_aspect("equal")
        ax.set_title(f"column density along {'z' if mp.axes[1] == 'y' else 'y'}")
        fig.colorbar(img, ax=ax, shrink=0.85, label="Sigma [mass/length^2]")
    fig.suptitle(f"{name}  t = {d.t:.4g}   N = {d.n}")
    return _save(fig, out)


def plot_profile(dump: scio.Dump | PathLike, out: PathLike, radius: float | None = None,
                 nbins: int = 30, name: str = "") -> Path:
    """Radial density profile of a single star against the Lane-Emden polytrope.

    Dots: every particle's SPH density at its distance from the centre of mass; line with
    error bars: the mean and scatter in ``nbins`` radial bins; dashed: the polytrope
    n = 1/(GAM - 1) of the dump's total mass and radius ``radius`` (default: the largest
    particle radius). Raises :class:`PlotError` for a binary (NLEFT < N).
    """
    d = dump if isinstance(dump, scio.Dump) else scio.read_dump(dump)
    if not isinstance(dump, scio.Dump):
        name = name or Path(os.fspath(dump)).name
    if d.nleft < d.n:
        raise PlotError(f"{name or 'dump'}: NLEFT={d.nleft} < N={d.n}: a binary, no single-star "
                        f"profile")
    prof = analysis.radial_profile(d.pos, d.am, d.rho, nbins=nbins)
    rstar = float(prof.r_particles.max()) if radius is None else float(radius)
    fig = _figure("profile")
    ax = fig.subplots()
    ax.plot(prof.r_particles, prof.rho_particles, ".", ms=1.5, color="0.6", alpha=0.5,
            label="particles (SPH density)")
    ok = prof.count > 0
    ax.errorbar(prof.r[ok], prof.rho_mean[ok], yerr=prof.rho_std[ok], fmt="o-", ms=3,
                color="C0", label="binned mean")
    if d.gam > 1.2:
        rr = np.linspace(0.0, rstar, 400)
        mass = float(np.sum(d.am))
        ax.plot(rr, analysis.polytrope_density(rr, d.gam, mass, rstar), "--", color="C3",
                lw=2, label=f"Lane-Emden n = {1 / (d.gam - 1):.3g} (M = {mass:.4g}, "
                f"R = {rstar:.4g})")
    ax.set_xlabel("r [code units]")
    ax.set_ylabel("rho [code units]")
    ax.set_xlim(0, max(rstar, float(prof.r_particles.max())) * 1.05)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=9)
    ax.set_title(f"Radial density profile {name}  t = {d.t:.4g}  N = {d.n}")
    return _save(fig, out)


def plot_separation(biout_path: PathLike, out: PathLike) -> Path:
    """Binary separation r12 and orbital angle against time, from biout.sph (spec §10.3)."""
    p = Path(os.fspath(biout_path))
    try:
        b = scio.read_biout(p)
    except scio.HistoryError as exc:
        raise PlotError(str(exc)) from None
    if len(b) == 0:
        raise PlotError(f"{p}: empty, no binary history to plot")
    if not np.any(np.asarray(b.r12) != 0):
        raise PlotError(f"{p}: r12 = 0 throughout (a single star), no binary orbit to plot")
    fig = _figure("separation")
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.plot(b.t, b.r12, "k")
    ax1.set_ylabel("separation r12 [code units]")
    ax1.grid(alpha=0.3)
    ax1.set_title(f"Binary orbit ({p.name})")
    ax2.plot(b.t, np.unwrap(2 * np.asarray(b.alpha)) / 2, "C0", label="alpha (orbit angle)")
    ax2.set_ylabel("angle [rad]")
    ax2.set_xlabel("t [code units]")
    ax2.grid(alpha=0.3)
    ax2.legend(loc="best", fontsize=9)
    return _save(fig, out)


def plot_densplot(dens_path: PathLike, out: PathLike,
                  shape: tuple[int, int, int] = analysis.DENSPLOT_SHAPE,
                  half: tuple[float, float, float] = analysis.DENSPLOT_HALF) -> Path:
    """A DENSPLOT grid (spec §10.8): the node values 0..254 in the planes z = 0 and y = 0."""
    p = Path(os.fspath(dens_path))
    try:
        g = analysis.read_densplot(p, shape)
    except ValueError as exc:
        raise PlotError(str(exc)) from None
    nx, ny, nz = shape
    xs, ys, zs = analysis.densplot_coordinates(shape, half)
    kz = int(np.argmin(np.abs(zs)))
    jy = int(np.argmin(np.abs(ys)))
    dx, dy, dz = (2 * hw / nn for nn, hw in zip(shape, half, strict=True))
    fig = _figure("densplot")
    axs = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1, 1]})
    panels = ((g[kz, :, :], (xs[0] - dx / 2, xs[-1] + dx / 2, ys[0] - dy / 2, ys[-1] + dy / 2),
               "y", f"z = {zs[kz]:.3g}"),
              (g[:, jy, :], (xs[0] - dx / 2, xs[-1] + dx / 2, zs[0] - dz / 2, zs[-1] + dz / 2),
               "z", f"y = {ys[jy]:.3g}"))
    for ax, (img, ext, yl, title) in zip(axs, panels, strict=True):
        im = ax.imshow(img, origin="lower", extent=ext, cmap="viridis", vmin=0, vmax=254,
                       interpolation="nearest")
        ax.set_xlabel("x [code units]")
        ax.set_ylabel(f"{yl} [code units]")
        ax.set_title(f"DENSPLOT slice {title}")
        ax.set_aspect("equal")
        fig.colorbar(im, ax=ax, shrink=0.85, label="INT(254.9 rho/rho_max)")
    m = re.search(r"(\d+)", p.stem)
    fig.suptitle(f"{p.name}" + (f"  (iteration {int(m.group(1))})" if m else ""))
    return _save(fig, out)


def plot_remnant(folder: PathLike, out: PathLike,
                 history: analysis.RemnantHistory | None = None) -> Path:
    """Bound and unbound mass of a run's outNNN.sph dumps against time.

    Bound gas, unbound gas (the ejecta) and, when the run has point masses, the remnant mass
    (bound gas + bound point masses), from :func:`analysis.remnant_history` (or ``history``
    when given, already computed for ``folder``). Dumps whose bound-set iteration did not
    converge are marked with open circles. Raises :class:`PlotError` naming the folder when
    it has no dumps.
    """
    d = Path(os.fspath(folder))
    if history is None:
        try:
            history = analysis.remnant_history(d)
        except analysis.RemnantError as exc:
            raise PlotError(str(exc)) from None
    h = history
    fig = _figure("remnant")
    ax = fig.subplots()
    ax.plot(h.t, h.bound_mass, "o-", ms=3, color="C0", label="bound gas")
    ax.plot(h.t, h.unbound_mass, "s-", ms=3, color="C3", label="unbound gas (ejecta)")
    if np.any(h.remnant_mass != h.bound_mass):
        ax.plot(h.t, h.remnant_mass, "--", color="k", label="remnant (bound gas + point masses)")
    bad = ~h.converged
    if np.any(bad):
        ax.plot(h.t[bad], h.bound_mass[bad], "o", ms=9, mfc="none", color="C1",
                label="bound set not converged")
    ax.set_xlabel("t [code units]")
    ax.set_ylabel("mass [code units]")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=9)
    ax.set_title(f"Bound and unbound mass ({d.name or d}, {len(h.t)} dumps)")
    return _save(fig, out)


def plot_mesa_comparison(dump: scio.Dump | PathLike, profile: PathLike, out: PathLike) -> Path:
    """A star built from a MESA profile (INAME 'erg') against that profile: the particles' SPH
    density and pressure at their radius (dots) and the profile's (line), log scales, in the
    dump's code units, with the rms deviations over 0.05 < r/R < 0.9 in the titles
    (:func:`analysis.compare_to_profile`). Raises :class:`PlotError` for a profile that cannot
    be read (the one-line message of :func:`starcrash.mesa.read_mesa_profile`)."""
    from . import mesa

    d = dump if isinstance(dump, scio.Dump) else scio.read_dump(dump)
    try:
        prof = mesa.read_mesa_profile(profile)
    except mesa.MesaProfileError as exc:
        raise PlotError(str(exc)) from None
    cmp = analysis.compare_to_profile(d, prof)
    units = analysis.CodeUnits(d.munit, d.runit)
    rp = np.asarray(prof.radius_cm) / units.runit
    fig = _figure("mesa")
    axes = fig.subplots(1, 2)
    for ax, sph, line, label, rms in (
            (axes[0], cmp.rho, np.asarray(prof.rho) / units.density, "rho", cmp.rms_rho),
            (axes[1], cmp.pressure, np.asarray(prof.pressure) / units.pressure, "P",
             cmp.rms_pressure)):
        ax.semilogy(cmp.r / cmp.radius, sph, ".", ms=1.5, color="0.5", alpha=0.5,
                    label="particles (SPH)")
        ax.semilogy(rp / cmp.radius, line, "-", color="C3", lw=1.5, label="MESA profile")
        for edge in cmp.window:
            ax.axvline(edge, color="0.7", lw=0.8, ls=":")
        ax.set_xlabel("r / R")
        ax.set_ylabel(f"{label} [code units]")
        ax.set_xlim(0, 1.05)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=9)
        ax.set_title(f"{label}: rms deviation {100 * rms:.2f}% over "
                     f"{cmp.window[0]:g} < r/R < {cmp.window[1]:g}")
    fig.suptitle(f"{Path(os.fspath(profile)).name} as {d.n} particles, t = {d.t:.4g}")
    return _save(fig, out)


# ---------------------------------------------------------------------------------------------

_DENS_RE = re.compile(r"^dens(\d+)\.dat$")


def _dens_files(folder: Path) -> list[Path]:
    found = [(int(mm.group(1)), e) for e in folder.iterdir()
             if (mm := _DENS_RE.match(e.name)) and e.is_file()]
    return [e for _, e in sorted(found)]


def plot_directory(folder: PathLike, out_dir: PathLike | None = None,
                   dump: PathLike | None = None, all_files: bool = False,
                   npix: int = 256) -> tuple[list[Path], list[str]]:
    """Draw every picture a run folder supports (``starcrash plot DIR``).

    energy.png (energy.sph), density_map_NNN.png and (single stars) profile_NNN.png of the
    last outNNN.sph (or of ``dump``; of every dump with ``all_files``), separation.png
    (biout.sph, if not empty) and densplot_NNNN.png of the last densNNNN.dat (every one with
    ``all_files``). PNGs go to ``out_dir`` (default DIR/plots). Returns the written files and
    a list of one-line notes on what was skipped and why. Raises :class:`PlotError` when the
    folder holds nothing to plot at all.
    """
    d = Path(os.fspath(folder))
    if not d.is_dir():
        raise PlotError(f"{d}: not a directory")
    outd = Path(os.fspath(out_dir)) if out_dir is not None else d / "plots"
    written: list[Path] = []
    notes: list[str] = []
    run = _read_run_input(d)

    energy = d / "energy.sph"
    if energy.exists():
        treloff = None
        if run is not None and run.nrelax > 0 and run.treloff < 1e29:
            treloff = run.treloff
        try:
            written.append(plot_energy(energy, outd / "energy.png", treloff=treloff))
        except PlotError as exc:
            notes.append(f"energy history skipped: {exc}")
    else:
        notes.append(f"energy history skipped: {energy} not found")

    if dump is not None:
        dumps = [Path(os.fspath(dump))]
    else:
        dumps = scio.iter_dumps(d)
        if not dumps and (d / "restart.sph").exists():
            dumps = [d / "restart.sph"]
        if dumps and not all_files:
            dumps = dumps[-1:]
    if not dumps:
        notes.append(f"density map and profile skipped: no outNNN.sph in {d}")
    for dp in dumps:
        dd = scio.read_dump(dp)
        tag = dp.stem[3:] if dp.stem.startswith("out") else dp.stem
        written.append(plot_density_map(dd, outd / f"density_map_{tag}.png", npix=npix,
                                        name=dp.name))
        profile_file = d / run.profilefile.strip() if run is not None and \
            run.profilefile.strip() else None
        if dd.nleft == dd.n and profile_file is not None and profile_file.is_file():
            # a star from a MESA profile (INAME 'erg'): against that profile, not Lane-Emden
            written.append(plot_mesa_comparison(dd, profile_file, outd / f"mesa_{tag}.png"))
        elif dd.nleft == dd.n:
            radius = run.rns if run is not None and run.rns > 0 else None
            written.append(plot_profile(dd, outd / f"profile_{tag}.png", radius=radius,
                                        name=dp.name))
        else:
            notes.append(f"profile of {dp.name} skipped: a binary (NLEFT < N)")

    biout = d / "biout.sph"
    if biout.exists() and biout.stat().st_size > 0:
        try:
            written.append(plot_separation(biout, outd / "separation.png"))
        except PlotError as exc:
            notes.append(f"binary separation skipped: {exc}")
    elif biout.exists():
        notes.append("binary separation skipped: biout.sph is empty (written only while "
                     "NRELAX = 0)")

    dens = _dens_files(d)
    for dp in dens if all_files else dens[-1:]:
        written.append(plot_densplot(dp, outd / f"densplot_{_DENS_RE.match(dp.name).group(1)}.png"))

    if not written:
        raise PlotError(f"{d}: nothing to plot (no energy.sph, outNNN.sph, biout.sph or "
                        f"densNNNN.dat)")
    return written, notes
