"""Gravitational waves from a StarCrash run: waveforms, luminosity and a PNG plot.

``gwdata.sph`` (spec §10.7) holds, every iteration of the dynamical phase, the second time
derivatives of the mass quadrupole, I''_ij (not traceless), in the centre-of-mass frame. In the
quadrupole approximation an observer at distance r in the direction n sees

    r h+ = (G/c^4) (e1.I''.e1 - e2.I''.e2),    r hx = (2 G/c^4) e1.I''.e2,

with (e1, e2, n) a right-handed orthonormal triad (the trace of I'' drops out). For n = z,
e1 = x, e2 = y, so r h+ = (G/c^4)(I''xx - I''yy) and r hx = (2G/c^4) I''xy, the "Hplus" and
"Hcross" that GWOUT prints. :func:`waveforms` returns r h c^2/(G M) (dimensionless) when the
total mass M and the speed of light c (SOL, code units) are given, else r h c^4/G
[mass length^2/time^2].

The luminosity is L = (G/(5 c^5)) sum_ij (d^3 Q_ij/dt^3)^2 with Q the traceless part of I,
d^3Q/dt^3 from a second-order finite difference of I'' in time.

Code units: G = 1; time, length and mass as in the run.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import io as scio

__all__ = [
    "GWError",
    "GWSummary",
    "analyse_directory",
    "luminosity",
    "observer_triad",
    "peters_dadt",
    "plot_gw",
    "point_mass_hplus_amplitude",
    "point_mass_luminosity",
    "quadrupole_ddot",
    "waveforms",
]

PathLike = str | os.PathLike

_AXES: dict[str, tuple[float, float, float]] = {
    "x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0),
    "-x": (-1.0, 0.0, 0.0), "-y": (0.0, -1.0, 0.0), "-z": (0.0, 0.0, -1.0),
}
#: For the coordinate axes the triad (e1, e2) is cyclic: x -> (y, z), y -> (z, x), z -> (x, y).
_TRIADS: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = {
    "x": ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    "y": ((0.0, 0.0, 1.0), (1.0, 0.0, 0.0)),
    "z": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
}


class GWError(ValueError):
    """Bad input for the GW analysis (the message names the file or the argument)."""


def quadrupole_ddot(data: np.recarray) -> tuple[np.ndarray, np.ndarray]:
    """Times and the symmetric tensors I''_ij, shape (n, 3, 3), from gwdata rows.

    Rows whose time does not increase (a restart that rewrote history) are dropped, so the
    result can be differentiated in time.
    """
    t = np.asarray(data["t"], dtype=np.float64)
    keep = np.ones(t.size, dtype=bool)
    if t.size:
        tmax = -np.inf
        for k, tk in enumerate(t):
            keep[k] = tk > tmax
            tmax = max(tmax, tk)
    t = t[keep]
    ii = np.empty((t.size, 3, 3))
    comps = {(0, 0): "ixx", (1, 1): "iyy", (2, 2): "izz", (0, 1): "ixy", (1, 2): "iyz",
             (0, 2): "ixz"}
    for (i, j), name in comps.items():
        col = np.asarray(data[name], dtype=np.float64)[keep]
        ii[:, i, j] = col
        ii[:, j, i] = col
    return t, ii


def observer_triad(direction: str | tuple[float, float, float] | np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Polarisation vectors (e1, e2) for an observer in ``direction``.

    ``direction`` is an axis name ('x', 'y', 'z', optionally with a leading '-') or a vector.
    (e1, e2, n) is right-handed. For the axes e1, e2 are the cyclically next coordinate axes
    (for '-z': e1 = y, e2 = x). For another vector, e1 is the normalised projection of the z
    axis (or of x when n is along z) onto the plane normal to n.
    """
    if isinstance(direction, str):
        key = direction.strip().lower()
        if key not in _AXES:
            raise GWError(f"observer direction {direction!r}: not one of x, y, z, -x, -y, -z")
        if key in _TRIADS:
            e1, e2 = (np.array(v) for v in _TRIADS[key])
            return e1, e2
        e1, e2 = (np.array(v) for v in _TRIADS[key[1:]])
        return e2, e1   # reversed n: swapping e1, e2 keeps the triad right-handed
    n = np.asarray(direction, dtype=np.float64).reshape(3)
    norm = float(np.linalg.norm(n))
    if not np.isfinite(norm) or norm == 0.0:
        raise GWError(f"observer direction {direction!r}: not a finite nonzero vector")
    n = n / norm
    ref = np.array([0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = ref - np.dot(ref, n) * n
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    return e1, e2


def waveforms(data: np.recarray, direction: str | tuple[float, float, float] = "z",
              mass: float | None = None, sol: float | None = None
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, h+, hx) for an observer in ``direction`` (quadrupole approximation, G = 1).

    With both ``mass`` (total mass M) and ``sol`` (c): r h c^2/(G M), dimensionless.
    Otherwise r h c^4/G = e1.I''.e1 - e2.I''.e2 and 2 e1.I''.e2 [mass length^2/time^2].
    """
    t, ii = quadrupole_ddot(data)
    e1, e2 = observer_triad(direction)
    hp = np.einsum("i,nij,j->n", e1, ii, e1) - np.einsum("i,nij,j->n", e2, ii, e2)
    hx = 2.0 * np.einsum("i,nij,j->n", e1, ii, e2)
    if mass is not None and sol is not None:
        if not (mass > 0 and sol > 0):
            raise GWError(f"mass={mass} and sol={sol} must both be > 0")
        scale = 1.0 / (mass * sol**2)
        hp = hp * scale
        hx = hx * scale
    return t, hp, hx


def luminosity(data: np.recarray, sol: float) -> tuple[np.ndarray, np.ndarray]:
    """(t, L): GW luminosity L = (1/(5 c^5)) sum_ij (d^3 Q_ij/dt^3)^2 [energy/time], G = 1.

    Q is the traceless quadrupole; d^3Q/dt^3 is the time derivative of the traceless part of
    I'', by second-order finite differences on the (non-uniform) output times.
    """
    if not sol > 0:
        raise GWError(f"sol={sol} must be > 0")
    t, ii = quadrupole_ddot(data)
    if t.size < 3:
        raise GWError("gwdata: need at least 3 rows to differentiate I'' in time")
    tr = np.trace(ii, axis1=1, axis2=2)
    q = ii - tr[:, None, None] * np.eye(3)[None] / 3.0
    q3 = np.gradient(q, t, axis=0, edge_order=2)
    return t, np.sum(q3**2, axis=(1, 2)) / (5.0 * sol**5)


def point_mass_hplus_amplitude(m1: float, m2: float, a: float, sol: float = 1.0) -> float:
    """Amplitude of r h+ for a circular point-mass binary seen face-on: 4 G^2 m1 m2/(c^4 a)."""
    return 4.0 * m1 * m2 / (sol**4 * a)


def point_mass_luminosity(m1: float, m2: float, a: float, sol: float) -> float:
    """(32/5) mu^2 a^4 Omega^6/c^5 with Omega^2 = G(m1+m2)/a^3 (circular orbit), G = 1."""
    mu = m1 * m2 / (m1 + m2)
    omega2 = (m1 + m2) / a**3
    return 32.0 / 5.0 * mu**2 * a**4 * omega2**3 / sol**5


def peters_dadt(m1: float, m2: float, a: float, sol: float) -> float:
    """Peters (1964) inspiral rate of a circular orbit: -(64/5) m1 m2 (m1+m2)/(c^5 a^3)."""
    return -64.0 / 5.0 * m1 * m2 * (m1 + m2) / (sol**5 * a**3)


@dataclass
class GWSummary:
    """What :func:`analyse_directory` found (code units)."""

    gwdata: Path           #: the gwdata.sph read
    png: Path | None       #: the plot written, if any
    mass: float            #: total mass M used for the scaling
    sol: float             #: speed of light c used
    direction: str         #: observer direction
    rows: int              #: rows of gwdata.sph used
    t0: float              #: first time
    t1: float              #: last time
    hmax: float            #: max over time of sqrt(h+^2 + hx^2), in r h c^2/(G M)
    lmean: float           #: time average of L over the run [energy/time]


def _run_mass_and_sol(folder: Path) -> tuple[float | None, float | None]:
    """Total mass from the newest dump (restart.sph or outNNN.sph) and SOL from sph.input."""
    from . import inputs

    mass = sol = None
    try:
        sol = float(inputs.read_input(folder / "sph.input", check=False).sol)
    except (inputs.InputError, OSError):
        sol = None
    dumps = [p for p in [folder / "restart.sph", *scio.iter_dumps(folder)] if p.exists()]
    if dumps:
        newest = max(dumps, key=lambda p: p.stat().st_mtime)
        try:
            d = scio.read_dump(newest)
            mass = float(np.sum(d.am))
            if sol is None:
                sol = float(d.sol)
        except scio.DumpError:
            pass
    return mass, sol


def plot_gw(data: np.recarray, out: PathLike, direction: str = "z", mass: float = 1.0,
            sol: float = 1.0, title: str = "") -> Path:
    """PNG of h+ and hx (r h c^2/(G M)) and of the GW luminosity against time."""
    from matplotlib.figure import Figure

    t, hp, hx = waveforms(data, direction, mass, sol)
    tl, lum = luminosity(data, sol)
    fig = Figure(figsize=(8.0, 6.0), dpi=100, layout="constrained")
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.plot(t, hp, lw=1.0, label=r"$h_+$")
    ax1.plot(t, hx, lw=1.0, label=r"$h_\times$")
    ax1.set_ylabel(r"$r\,h\,c^2/(GM)$")
    ax1.legend(loc="upper right")
    ax1.set_title(title or f"observer on {direction}, c = {sol:g}, M = {mass:g}")
    ax2.plot(tl, lum, lw=1.0, color="C3")
    ax2.set_ylabel(r"$L_{GW}$ [code units]")
    ax2.set_xlabel("t [code units]")
    path = Path(os.fspath(out))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png")
    return path


def analyse_directory(folder: PathLike, out: PathLike | None = None, direction: str = "z",
                      mass: float | None = None, sol: float | None = None,
                      plot: bool = True) -> GWSummary:
    """Read ``folder/gwdata.sph``, scale with M (newest dump) and c (sph.input SOL) unless
    given, and write the PNG (default ``folder/gw.png``). Raises :class:`GWError`."""
    folder = Path(os.fspath(folder))
    path = folder / "gwdata.sph"
    if not path.exists():
        raise GWError(f"{path}: not found (GWOUT writes it only while NRELAX = 0)")
    try:
        data = scio.read_gwdata(path)
    except scio.HistoryError as exc:
        raise GWError(str(exc)) from None
    if len(data) < 3:
        raise GWError(f"{path}: {len(data)} rows, need at least 3")
    run_mass, run_sol = _run_mass_and_sol(folder)
    mass = mass if mass is not None else run_mass
    sol = sol if sol is not None else run_sol
    if mass is None:
        raise GWError(f"{folder}: no dump to take the total mass from; give it (--mass)")
    if sol is None:
        raise GWError(f"{folder / 'sph.input'}: SOL not readable; give it (--sol)")
    t, hp, hx = waveforms(data, direction, mass, sol)
    tl, lum = luminosity(data, sol)
    span = tl[-1] - tl[0]
    lmean = float(np.sum(0.5 * (lum[1:] + lum[:-1]) * np.diff(tl)) / span) if span > 0 \
        else float(lum[0])
    png = None
    if plot:
        png = plot_gw(data, out if out is not None else folder / "gw.png", direction, mass, sol)
    return GWSummary(gwdata=path, png=png, mass=mass, sol=sol, direction=str(direction),
                     rows=int(t.size), t0=float(t[0]), t1=float(t[-1]),
                     hmax=float(np.max(np.hypot(hp, hx))), lmean=lmean)
