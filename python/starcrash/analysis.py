"""Diagnostics of StarCrash runs: SPH maps, radial profiles, Lane-Emden polytropes, DENSPLOT grids.

Everything here is plain numpy and works on the arrays of a dump (``starcrash.io.Dump``) or on
any particle set; nothing needs the compiled core. Code units throughout (G = 1; lengths, masses
and times in the units of the run's AMNS and RNS).

* :func:`kernel_w` -- the cubic-spline kernel W(u) of spec §2 (support u < 2).
* :func:`sph_map` -- column density or slice density on a pixel grid, summed with the kernel.
* :func:`ring_asymmetry` -- azimuthal scatter of a map in rings (circular symmetry check).
* :func:`lane_emden`, :func:`polytrope_density` -- numerical Lane-Emden solution for any
  index 0 <= n < 5 and the density profile of a polytrope of given mass and radius.
* :func:`radial_profile` -- the SPH density of the particles binned in radius.
* :func:`spherical_density` -- the spherical average of the SPH density field at given radii
  (exact for the cubic spline; no binning, so no lattice-shell noise), e.g. a blast's peak.
* :func:`read_densplot` -- the densNNNN.dat grids of DENSPLOT (spec §10.8).
* :func:`specific_internal_energy`, :func:`dump_velocities` -- u and the synchronous velocities
  of a dump.
* :func:`bound_mass_split`, :func:`remnant_state` -- bound and unbound (ejected) mass, iterated
  in the rest frame of the remnant, and the remnant's centre of mass, R90, spin and Omega(R).
* :func:`remnant_history` -- the same for every outNNN.sph of a run folder.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Union

import numpy as np

PathLike = Union[str, "os.PathLike[str]"]

__all__ = [
    "BOUND_MAX_ITER",
    "CodeUnits",
    "DENSPLOT_HALF",
    "DENSPLOT_SHAPE",
    "PTMASS_COLUMNS",
    "ProfileComparison",
    "LaneEmden",
    "RadialProfile",
    "RemnantError",
    "RemnantHistory",
    "RemnantState",
    "RotationProfile",
    "SphMap",
    "bound_mass_split",
    "centre_of_mass",
    "column_kernel",
    "compare_to_profile",
    "densplot_coordinates",
    "densplot_grid",
    "dump_pressure",
    "dump_velocities",
    "gas_radiation_temperature",
    "kernel_w",
    "lane_emden",
    "mass_radius",
    "polytrope_density",
    "ptmass_potential",
    "radial_profile",
    "read_densplot",
    "remnant_history",
    "remnant_state",
    "ring_asymmetry",
    "specific_internal_energy",
    "sph_map",
    "spherical_density",
    "virial_ratio",
]

# ---------------------------------------------------------------------------------------------
# Kernel (spec §2)
# ---------------------------------------------------------------------------------------------


def kernel_w(u: np.ndarray | float) -> np.ndarray:
    """The cubic spline W(u) of spec §2 (normalised in 3-D: int W(r/h)/h^3 d^3r = 1).

    W = (1 - 3/2 u^2 + 3/4 u^3)/pi for u < 1, (2 - u)^3/(4 pi) for 1 <= u < 2, 0 beyond.
    """
    u = np.asarray(u, dtype=np.float64)
    out = np.zeros_like(u)
    a = u < 1.0
    b = (u >= 1.0) & (u < 2.0)
    ua = u[a]
    out[a] = (1.0 - 1.5 * ua * ua + 0.75 * ua * ua * ua) / math.pi
    out[b] = 0.25 * (2.0 - u[b]) ** 3 / math.pi
    return out


_COLUMN_TABLE: tuple[np.ndarray, np.ndarray] | None = None


def column_kernel(q: np.ndarray | float) -> np.ndarray:
    """The line-of-sight integral F(q) = int W(sqrt(q^2 + s^2)) ds of the kernel, q = R/h.

    A column density is sum_j m_j F(R_j/h_j)/h_j^2; int F(q) 2 pi q dq = 1. F is tabulated once
    (Simpson's rule on 2001 nodes of q in [0, 2]) and interpolated linearly; F = 0 for q >= 2.
    """
    global _COLUMN_TABLE
    if _COLUMN_TABLE is None:
        qt = np.linspace(0.0, 2.0, 2001)
        s = np.linspace(0.0, 1.0, 401)  # fraction of the half chord sqrt(4 - q^2)
        chord = np.sqrt(np.maximum(4.0 - qt * qt, 0.0))
        ss = s[None, :] * chord[:, None]
        vals = kernel_w(np.sqrt(qt[:, None] ** 2 + ss**2))
        wts = np.ones(s.size)
        wts[1:-1:2] = 4.0
        wts[2:-1:2] = 2.0
        ds = chord / (s.size - 1)
        ft = 2.0 * (vals @ wts) * ds / 3.0
        _COLUMN_TABLE = (qt, ft)
    qt, ft = _COLUMN_TABLE
    q = np.asarray(q, dtype=np.float64)
    return np.interp(q, qt, ft, right=0.0)


# ---------------------------------------------------------------------------------------------
# SPH maps
# ---------------------------------------------------------------------------------------------


@dataclass
class SphMap:
    """A 2-D map on a square pixel grid.

    ``values[j, i]`` is the value at pixel centre (``xc[i]``, ``yc[j]``) (row = vertical axis, as
    matplotlib's ``imshow(origin='lower')`` wants it). ``kind`` is 'column' (surface density,
    mass/length^2) or 'slice' (density in the plane, mass/length^3). ``axes`` names the two map
    axes, e.g. ('x', 'y'); ``extent`` = (xmin, xmax, ymin, ymax) of the pixel edges [length].
    """

    values: np.ndarray
    xc: np.ndarray
    yc: np.ndarray
    extent: tuple[float, float, float, float]
    kind: str
    axes: tuple[str, str]


_AXES = {"x": 0, "y": 1, "z": 2}


def sph_map(pos: np.ndarray, m: np.ndarray, h: np.ndarray, *, kind: str = "column",
            axes: tuple[str, str] = ("x", "y"), centre: tuple[float, float] = (0.0, 0.0),
            half_width: float = 1.5, npix: int = 256, plane: float = 0.0,
            max_batch: int = 4_000_000) -> SphMap:
    """Column density or slice density of SPH particles on an ``npix`` x ``npix`` grid.

    pos (n, 3) positions, m masses, h smoothing lengths (code units). The map covers
    ``centre +- half_width`` in the two ``axes``; the third axis is the line of sight.

    * kind='column': Sigma(X, Y) = sum_j m_j F(R_j/h_j)/h_j^2 with the projected kernel F of
      :func:`column_kernel` (mass per area).
    * kind='slice': rho(X, Y) = sum_j m_j W(d_j/h_j)/h_j^3 in the plane ``third axis = plane``
      (the SPH density there, mass per volume).

    Every particle is spread over the pixels within 2h of it, with h raised to half a pixel
    where it is smaller, so that no particle falls between the pixel centres. The work is
    vectorised in batches of at most ``max_batch`` particle-pixel pairs.
    """
    if kind not in ("column", "slice"):
        raise ValueError(f"kind={kind!r} must be 'column' or 'slice'")
    if len(axes) != 2 or axes[0] == axes[1] or any(a not in _AXES for a in axes):
        raise ValueError(f"axes={axes!r} must be two different names of 'x', 'y', 'z'")
    if npix < 2 or not half_width > 0:
        raise ValueError("npix must be >= 2 and half_width > 0")
    pos = np.asarray(pos, dtype=np.float64)
    m = np.asarray(m, dtype=np.float64)
    h = np.asarray(h, dtype=np.float64)
    ia, ib = _AXES[axes[0]], _AXES[axes[1]]
    ic = 3 - ia - ib
    xmin = centre[0] - half_width
    ymin = centre[1] - half_width
    dx = 2.0 * half_width / npix
    xc = xmin + (np.arange(npix) + 0.5) * dx
    yc = ymin + (np.arange(npix) + 0.5) * dx
    hx = np.maximum(h, 0.5 * dx)
    px, py, pz = pos[:, ia], pos[:, ib], pos[:, ic]
    sel = (h > 0) & (px + 2 * hx > xmin) & (px - 2 * hx < xmin + 2 * half_width) \
        & (py + 2 * hx > ymin) & (py - 2 * hx < ymin + 2 * half_width)
    if kind == "slice":
        sel &= np.abs(pz - plane) < 2 * hx
    idx = np.nonzero(sel)[0]
    flat = np.zeros(npix * npix)
    if idx.size:
        # pixel half-width of each particle's stencil; group particles by it
        k_of = np.ceil(2.0 * hx[idx] / dx).astype(np.int64) + 1
        k_of = np.minimum(k_of, npix)
        for k in np.unique(k_of):
            grp = idx[k_of == k]
            off = np.arange(-k, k + 1)
            oi, oj = np.meshgrid(off, off, indexing="xy")
            oi = oi.ravel()
            oj = oj.ravel()
            step = max(1, max_batch // oi.size)
            for s0 in range(0, grp.size, step):
                g = grp[s0:s0 + step]
                i0 = np.floor((px[g] - xmin) / dx).astype(np.int64)
                j0 = np.floor((py[g] - ymin) / dx).astype(np.int64)
                ii = i0[:, None] + oi[None, :]
                jj = j0[:, None] + oj[None, :]
                inside = (ii >= 0) & (ii < npix) & (jj >= 0) & (jj < npix)
                ddx = xmin + (ii + 0.5) * dx - px[g][:, None]
                ddy = ymin + (jj + 0.5) * dx - py[g][:, None]
                hg = hx[g][:, None]
                if kind == "column":
                    q = np.sqrt(ddx * ddx + ddy * ddy) / hg
                    val = m[g][:, None] * column_kernel(q) / hg**2
                else:
                    dz = (pz[g] - plane)[:, None]
                    q = np.sqrt(ddx * ddx + ddy * ddy + dz * dz) / hg
                    val = m[g][:, None] * kernel_w(q) / hg**3
                keep = inside & (q < 2.0)
                flat += np.bincount((jj * npix + ii)[keep], weights=val[keep],
                                    minlength=npix * npix)
    values = flat.reshape(npix, npix)
    extent = (xmin, xmin + 2 * half_width, ymin, ymin + 2 * half_width)
    return SphMap(values=values, xc=xc, yc=yc, extent=extent, kind=kind,
                  axes=(axes[0], axes[1]))


def ring_asymmetry(smap: SphMap, centre: tuple[float, float] = (0.0, 0.0), rmax: float = 1.0,
                   nrings: int = 10, nsectors: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """Departure of a map from circular symmetry about ``centre``.

    The disc r < ``rmax`` is cut into ``nrings`` equal rings and each ring into ``nsectors``
    equal angular sectors. For each ring the result is std/mean of the sector means: 0 for a
    circularly symmetric map, and (unlike the scatter of single pixels) insensitive to the
    radial gradient across a ring. Returns the ring radii and these values (NaN for a ring
    with an empty sector or zero mean).
    """
    xx, yy = np.meshgrid(smap.xc - centre[0], smap.yc - centre[1], indexing="xy")
    rr = np.hypot(xx, yy)
    sector = np.floor((np.arctan2(yy, xx) + math.pi) / (2 * math.pi) * nsectors).astype(int)
    sector = np.clip(sector, 0, nsectors - 1)
    edges = np.linspace(0.0, rmax, nrings + 1)
    radii = 0.5 * (edges[1:] + edges[:-1])
    scatter = np.full(nrings, np.nan)
    for k in range(nrings):
        ring = (rr >= edges[k]) & (rr < edges[k + 1])
        cnt = np.bincount(sector[ring], minlength=nsectors)
        if np.any(cnt == 0):
            continue
        means = np.bincount(sector[ring], weights=smap.values[ring], minlength=nsectors) / cnt
        if means.mean() > 0:
            scatter[k] = float(means.std() / means.mean())
    return radii, scatter


def centre_of_mass(pos: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Mass-weighted centre (3,) of positions (n, 3) [length]."""
    m = np.asarray(m, dtype=np.float64)
    return (np.asarray(pos, dtype=np.float64) * m[:, None]).sum(axis=0) / m.sum()


# ---------------------------------------------------------------------------------------------
# Lane-Emden polytropes
# ---------------------------------------------------------------------------------------------


@dataclass
class LaneEmden:
    """Numerical solution theta(xi) of the Lane-Emden equation of index ``n``.

    ``xi``, ``theta``, ``dtheta`` on the integration grid up to the first zero ``xi1``
    (theta(xi1) = 0, last grid point); ``dtheta1`` = theta'(xi1) (< 0).
    """

    n: float
    xi: np.ndarray
    theta: np.ndarray
    dtheta: np.ndarray
    xi1: float
    dtheta1: float

    def central_density(self, mass: float, radius: float) -> float:
        """rho_c = xi1 M / (4 pi |theta'(xi1)| R^3) of a polytrope of mass M and radius R."""
        return self.xi1 * mass / (4.0 * math.pi * abs(self.dtheta1) * radius**3)

    def polytropic_constant(self, mass: float, radius: float) -> float:
        """K of P = K rho^(1+1/n): K = 4 pi R^2 rho_c^(1-1/n) / ((n+1) xi1^2) (G = 1; n > 0)."""
        if not self.n > 0:
            raise ValueError("the polytropic constant needs n > 0")
        rhoc = self.central_density(mass, radius)
        return 4.0 * math.pi * radius**2 * rhoc ** (1.0 - 1.0 / self.n) / ((self.n + 1.0)
                                                                         * self.xi1**2)


def lane_emden(n: float, step: float = 1.0e-3) -> LaneEmden:
    """Integrate theta'' = -2 theta'/xi - theta^n from the centre to the first zero (RK4).

    Starts at xi = step with the series theta = 1 - xi^2/6 + n xi^4/120, theta' = -xi/3 +
    n xi^3/30, steps with classical RK4 of size ``step`` until theta changes sign, then lands
    on the zero with Newton iterations on a last RK4 step of adjusted length. Accurate to
    ~1e-10 in xi1 for the default step (n = 1: xi1 = pi, theta'(xi1) = -1/pi). Raises
    ``ValueError`` for n < 0 or n >= 5 (no finite radius).
    """
    if not 0.0 <= n < 5.0:
        raise ValueError(f"polytropic index n={n} must be in [0, 5) for a finite star")

    def rhs(x: float, th: float, dth: float) -> tuple[float, float]:
        return dth, -2.0 * dth / x - max(th, 0.0) ** n

    def rk4(x: float, th: float, dth: float, hs: float) -> tuple[float, float]:
        k1 = rhs(x, th, dth)
        k2 = rhs(x + hs / 2, th + hs / 2 * k1[0], dth + hs / 2 * k1[1])
        k3 = rhs(x + hs / 2, th + hs / 2 * k2[0], dth + hs / 2 * k2[1])
        k4 = rhs(x + hs, th + hs * k3[0], dth + hs * k3[1])
        return (th + hs / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]),
                dth + hs / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]))

    x = step
    th = 1.0 - x * x / 6.0 + n * x**4 / 120.0
    dth = -x / 3.0 + n * x**3 / 30.0
    xs, ths, dths = [0.0, x], [1.0, th], [0.0, dth]
    while True:
        th_new, dth_new = rk4(x, th, dth, step)
        if th_new <= 0.0:
            break
        x += step
        th, dth = th_new, dth_new
        xs.append(x)
        ths.append(th)
        dths.append(dth)
        if x > 50.0:
            raise ValueError(f"Lane-Emden n={n}: no zero found before xi = 50")
    # Newton on the length s of the last step: theta(x + s) = 0.
    s = -th / dth
    for _ in range(30):
        th_s, dth_s = rk4(x, th, dth, s)
        ds = -th_s / dth_s
        s += ds
        if abs(ds) < 1e-15 * max(1.0, x):
            break
    th_s, dth_s = rk4(x, th, dth, s)
    xs.append(x + s)
    ths.append(0.0)
    dths.append(dth_s)
    return LaneEmden(n=float(n), xi=np.array(xs), theta=np.array(ths), dtheta=np.array(dths),
                     xi1=float(x + s), dtheta1=float(dth_s))


def polytrope_density(r: np.ndarray | float, gam: float, mass: float = 1.0,
                      radius: float = 1.0) -> np.ndarray:
    """Density rho(r) = rho_c theta(xi1 r/R)^n of the polytrope n = 1/(GAM - 1) with the given
    mass and radius (0 outside R). GAM > 6/5 is needed for a finite radius."""
    if not gam > 1.2:
        raise ValueError(f"GAM={gam} must be > 6/5 for a polytrope of finite radius")
    le = lane_emden(1.0 / (gam - 1.0))
    rhoc = le.central_density(mass, radius)
    r = np.asarray(r, dtype=np.float64)
    xi = np.minimum(le.xi1 * np.abs(r) / radius, le.xi1)
    # cubic Hermite interpolation between the RK4 nodes (theta and theta' are both known)
    k = np.clip(np.searchsorted(le.xi, xi, side="right") - 1, 0, le.xi.size - 2)
    x0, x1 = le.xi[k], le.xi[k + 1]
    hk = x1 - x0
    s = (xi - x0) / hk
    h00 = (1 + 2 * s) * (1 - s) ** 2
    h10 = s * (1 - s) ** 2
    h01 = s * s * (3 - 2 * s)
    h11 = s * s * (s - 1)
    th = h00 * le.theta[k] + h10 * hk * le.dtheta[k] + h01 * le.theta[k + 1] \
        + h11 * hk * le.dtheta[k + 1]
    th = np.where(np.abs(r) < radius, th, 0.0)
    return rhoc * np.maximum(th, 0.0) ** le.n


# ---------------------------------------------------------------------------------------------
# Radial profiles
# ---------------------------------------------------------------------------------------------


@dataclass
class RadialProfile:
    """Particle densities binned in radius about ``centre``.

    ``r`` bin centres; ``rho_mean``, ``rho_std`` mean and standard deviation of the SPH density
    of the particles in each bin (NaN where empty); ``count`` particles per bin; ``rho_shell``
    the shell density (mass in the shell / shell volume); ``r_particles``, ``rho_particles``
    every particle's radius and density.
    """

    r: np.ndarray
    rho_mean: np.ndarray
    rho_std: np.ndarray
    count: np.ndarray
    rho_shell: np.ndarray
    r_particles: np.ndarray
    rho_particles: np.ndarray
    centre: np.ndarray


def radial_profile(pos: np.ndarray, m: np.ndarray, rho: np.ndarray, nbins: int = 30,
                   rmax: float | None = None, centre: np.ndarray | None = None) -> RadialProfile:
    """Radial profile of a star: SPH densities binned in r = |x - centre| (default: the centre
    of mass), ``nbins`` equal bins out to ``rmax`` (default: the largest radius)."""
    pos = np.asarray(pos, dtype=np.float64)
    m = np.asarray(m, dtype=np.float64)
    rho = np.asarray(rho, dtype=np.float64)
    c = centre_of_mass(pos, m) if centre is None else np.asarray(centre, dtype=np.float64)
    r = np.sqrt(((pos - c) ** 2).sum(axis=1))
    top = float(r.max()) if rmax is None else float(rmax)
    edges = np.linspace(0.0, top, nbins + 1)
    which = np.clip(np.digitize(r, edges) - 1, 0, nbins - 1)
    inside = r <= top
    count = np.bincount(which[inside], minlength=nbins)
    s1 = np.bincount(which[inside], weights=rho[inside], minlength=nbins)
    s2 = np.bincount(which[inside], weights=rho[inside] ** 2, minlength=nbins)
    ms = np.bincount(which[inside], weights=m[inside], minlength=nbins)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(count > 0, s1 / np.maximum(count, 1), np.nan)
        std = np.where(count > 0, np.sqrt(np.maximum(s2 / np.maximum(count, 1) - mean**2, 0.0)),
                       np.nan)
    vol = 4.0 / 3.0 * math.pi * (edges[1:] ** 3 - edges[:-1] ** 3)
    return RadialProfile(r=0.5 * (edges[1:] + edges[:-1]), rho_mean=mean, rho_std=std,
                         count=count, rho_shell=ms / vol, r_particles=r, rho_particles=rho,
                         centre=c)


def _spline_moment(q: np.ndarray) -> np.ndarray:
    """P(q) = int_0^q w(s) s ds for the cubic spline w of :func:`kernel_w` (support q < 2)."""
    q = np.clip(np.asarray(q, dtype=np.float64), 0.0, 2.0)
    inner = (q * q / 2.0 - 3.0 * q**4 / 8.0 + 3.0 * q**5 / 20.0) / math.pi
    u = 2.0 - q
    outer = (0.275 + 0.25 * (0.3 - (u**4 / 2.0 - u**5 / 5.0))) / math.pi
    return np.where(q < 1.0, inner, outer)


def spherical_density(pos: np.ndarray, m: np.ndarray, h: np.ndarray, radii: np.ndarray,
                      centre: np.ndarray | None = None) -> np.ndarray:
    """The SPH density field rho(x) = sum_j m_j W(|x - x_j|, h_j) (cubic spline, support 2 h)
    averaged over the sphere |x - centre| = r, for every r in ``radii`` [mass/length^3].

    Exact for each particle: the average of W over a sphere of radius r about a particle at
    distance r_j is (P(q+) - P(q-)) / (2 r r_j h_j) with q+- = (r + r_j)/h_j and |r - r_j|/h_j,
    P(q) = int_0^q w(s) s ds. Unlike shell averages of the particles' densities (which sample
    the discrete shells of a lattice when the shells are thinner than h) it is smooth in r, so
    the radius of its maximum is where the SPH solution puts a density peak. ``centre`` defaults
    to the origin.
    """
    pos = np.asarray(pos, dtype=np.float64)
    m = np.asarray(m, dtype=np.float64)
    h = np.asarray(h, dtype=np.float64)
    c = np.zeros(3) if centre is None else np.asarray(centre, dtype=np.float64)
    rj = np.sqrt(((pos - c) ** 2).sum(axis=1))
    radii = np.asarray(radii, dtype=np.float64)
    out = np.zeros(radii.shape)
    for k, r in np.ndenumerate(radii):
        near = np.abs(r - rj) < 2.0 * h
        rn, hn, mn = rj[near], h[near], m[near]
        if r <= 0.0:
            out[k] = np.sum(mn * kernel_w(rn / hn) / hn**3)
            continue
        tiny = rn < 1e-12 * hn   # a particle at the centre: W itself
        rs = np.where(tiny, 1.0, rn)
        ring = (_spline_moment((r + rn) / hn) - _spline_moment(np.abs(r - rn) / hn)) / (
            2.0 * r * rs * hn)
        out[k] = np.sum(mn * np.where(tiny, kernel_w(r / hn) / hn**3, ring))
    return out


# ---------------------------------------------------------------------------------------------
# DENSPLOT grids (spec §10.8)
# ---------------------------------------------------------------------------------------------

#: Default DENSPLOT grid (nx, ny, nz) and box half-widths (x, y, z) of spec §10.8.
DENSPLOT_SHAPE: tuple[int, int, int] = (96, 96, 48)
DENSPLOT_HALF: tuple[float, float, float] = (4.0, 4.0, 2.0)


def read_densplot(path: PathLike, shape: tuple[int, int, int] | None = None) -> np.ndarray:
    """Read a densNNNN.dat grid (spec §10.8): one Fortran unformatted record of int32, x fastest.

    Returns an int32 array indexed [k, j, i] (z, y, x), values 0..254. ``shape`` = (nx, ny, nz)
    defaults to 96 x 96 x 48 and must match the record length. Either byte order is accepted.
    Raises ``ValueError`` naming the file when it is not such a record.
    """
    p = os.fspath(path)
    nx, ny, nz = DENSPLOT_SHAPE if shape is None else shape
    try:
        data = open(p, "rb").read()
    except OSError as exc:
        raise ValueError(f"{p}: cannot read: {exc.strerror or exc}") from None
    nbytes = 4 * nx * ny * nz
    if len(data) != nbytes + 8:
        raise ValueError(f"{p}: not a DENSPLOT grid of {nx}x{ny}x{nz} int32 "
                         f"({nbytes + 8} bytes expected, found {len(data)})")
    for bo in ("<", ">"):
        head = int(np.frombuffer(data[:4], dtype=f"{bo}i4")[0])
        tail = int(np.frombuffer(data[-4:], dtype=f"{bo}i4")[0])
        if head == nbytes and tail == nbytes:
            grid = np.frombuffer(data[4:-4], dtype=f"{bo}i4").astype(np.int32)
            return grid.reshape(nz, ny, nx)
    raise ValueError(f"{p}: bad record markers for a DENSPLOT grid of {nx}x{ny}x{nz}")


def densplot_coordinates(shape: tuple[int, int, int] = DENSPLOT_SHAPE,
                         half: tuple[float, float, float] = DENSPLOT_HALF
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Node coordinates of a DENSPLOT grid: node n = 1..N of an axis sits at -L + 2 L n/N."""
    return tuple(-hw + 2.0 * hw * np.arange(1, nn + 1) / nn  # type: ignore[return-value]
                 for nn, hw in zip(shape, half, strict=True))


def densplot_grid(pos: np.ndarray, m: np.ndarray, h: np.ndarray,
                  shape: tuple[int, int, int] = DENSPLOT_SHAPE,
                  half: tuple[float, float, float] = DENSPLOT_HALF,
                  rhoscale: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The DENSPLOT grid of spec §10.8 computed in numpy from particles (code units).

    Returns (rho, scaled): the SPH density on the nodes, indexed [k, j, i] (z, y, x), and the
    legacy int32 values INT(rho 254.9/rho_max) (rho_max = the grid maximum, or ``rhoscale`` when
    > 0, then clamped to 0..254). Same stencil as the Fortran DENSPLOT: the nodes within
    INT(2h/dx) + 1 of the base node INT((x + L)/dx) in each dimension.
    """
    pos = np.asarray(pos, dtype=np.float64)
    m = np.asarray(m, dtype=np.float64)
    h = np.asarray(h, dtype=np.float64)
    nx, ny, nz = shape
    spacing = [2.0 * hw / nn for nn, hw in zip(shape, half, strict=True)]
    rho = np.zeros((nz, ny, nx))
    nodes = densplot_coordinates(shape, half)
    for p in range(pos.shape[0]):
        hp = h[p]
        if not hp > 0:
            continue
        ranges = []
        for ax in range(3):
            dx = spacing[ax]
            nn = shape[ax]
            if abs(pos[p, ax]) >= 2 * half[ax] + 2 * hp:
                break
            nh = nn if 2 * hp / dx > nn else int(2 * hp / dx) + 1
            base = int((pos[p, ax] + half[ax]) / dx)   # truncation toward zero, as INT()
            lo, hi = max(1, base - nh), min(nn, base + nh)
            if lo > hi:
                break
            ranges.append((lo, hi))
        else:
            (i1, i2), (j1, j2), (k1, k2) = ranges
            xs = nodes[0][i1 - 1:i2] - pos[p, 0]
            ys = nodes[1][j1 - 1:j2] - pos[p, 1]
            zs = nodes[2][k1 - 1:k2] - pos[p, 2]
            d = np.sqrt(zs[:, None, None] ** 2 + ys[None, :, None] ** 2 + xs[None, None, :] ** 2)
            rho[k1 - 1:k2, j1 - 1:j2, i1 - 1:i2] += m[p] * kernel_w(d / hp) / hp**3
    rmax = rhoscale if rhoscale > 0 else float(rho.max())
    if not rmax > 0:
        return rho, np.zeros(rho.shape, dtype=np.int32)
    scaled = np.clip(rho * (254.9 / rmax), 0.0, 254.0).astype(np.int32)
    return rho, scaled


# ---------------------------------------------------------------------------------------------
# Bound and unbound mass, the merger remnant
# ---------------------------------------------------------------------------------------------

#: Default cap on the iterations of the bound set in :func:`bound_mass_split`.
BOUND_MAX_ITER = 100
#: Columns of a dump's point-mass table ``ptmass`` (k, 8).
PTMASS_COLUMNS: tuple[str, ...] = ("m", "x", "y", "z", "vx", "vy", "vz", "h")


class RemnantError(ValueError):
    """A run folder with no dumps to analyse (or a bad argument); the message names it."""


@dataclass
class RotationProfile:
    """Angular velocity of the bound material in cylindrical shells about the spin axis.

    ``edges`` (nbins + 1) and ``r`` (bin centres) are cylindrical radii R_perp, the distance
    from the spin axis through the remnant centre of mass [length]; ``omega`` is
    sum m (r x v).n / sum m R_perp^2 in each shell [1/time] (NaN where a shell holds no
    mass); ``mass`` the bound mass of each shell [mass]; ``axis`` the unit vector n.
    """

    edges: np.ndarray
    r: np.ndarray
    omega: np.ndarray
    mass: np.ndarray
    axis: np.ndarray


@dataclass
class RemnantState:
    """The bound/unbound split of one particle set and the remnant it leaves (code units).

    Attributes
    ----------
    bound : ndarray of bool
        Gas particles bound to the remnant, (n,).
    ptmass_bound : ndarray of bool
        Point masses bound to the remnant, (k,) (k may be 0).
    bound_mass, unbound_mass : float
        Gas mass bound to the remnant, and unbound (the ejecta) [mass]; they sum to
        ``gas_mass``.
    gas_mass : float
        Total gas mass [mass].
    ptmass_bound_mass, ptmass_unbound_mass : float
        Point mass bound to the remnant, and unbound [mass].
    remnant_mass : float
        Mass of the remnant: the bound gas and the bound point masses [mass].
    com, vcom : ndarray
        Centre-of-mass position [length] and velocity [length/time] (3,) of the remnant
        (bound gas and bound point masses); NaN when nothing is bound.
    r90 : float
        Radius about ``com`` that contains 90% of ``remnant_mass`` [length] (NaN when
        nothing is bound).
    spin : ndarray
        Spin angular momentum (3,) of the remnant about ``com``, in its rest frame
        [mass length^2/time].
    rotation : RotationProfile
        Omega(R_perp) of the remnant in cylindrical shells about the spin axis.
    iterations : int
        Passes of the bound-set iteration made.
    converged : bool
        True when the bound set stopped changing within the iteration cap.
    """

    bound: np.ndarray
    ptmass_bound: np.ndarray
    bound_mass: float
    unbound_mass: float
    gas_mass: float
    ptmass_bound_mass: float
    ptmass_unbound_mass: float
    remnant_mass: float
    com: np.ndarray
    vcom: np.ndarray
    r90: float
    spin: np.ndarray
    rotation: RotationProfile
    iterations: int
    converged: bool

    @property
    def spin_magnitude(self) -> float:
        """|J| of the remnant [mass length^2/time]."""
        return float(np.sqrt(np.sum(self.spin**2)))


def specific_internal_energy(dump: object) -> np.ndarray:
    """Specific internal energy u of every particle of a dump [length^2/time^2].

    With NINTVAR = 1 (the default of StarCrash 1.0, and of dumps that do not record NINTVAR)
    the dump's ``a`` is the entropic variable A of P = A rho^GAM, so u = P/((GAM - 1) rho) =
    A rho^(GAM - 1)/(GAM - 1). With NINTVAR = 2 ``a`` is u itself.

    Parameters
    ----------
    dump : starcrash.io.Dump
        Needs ``a``, ``rho``, ``gam`` and (optionally) ``nintvar``.

    Returns
    -------
    ndarray
        u, (n,) float64 [length^2/time^2].

    Raises
    ------
    ValueError
        For NINTVAR = 1 with GAM = 1 (A rho^GAM is then an isothermal P and u is not
        defined by it), or an unknown NINTVAR.
    """
    nintvar = int(getattr(dump, "nintvar", 1))
    a = np.asarray(dump.a, dtype=np.float64)
    if nintvar == 2:
        return a.copy()
    if nintvar != 1:
        raise ValueError(f"NINTVAR={nintvar}: unknown internal variable (1 = entropic "
                         f"variable A, 2 = specific internal energy u)")
    gm1 = float(dump.gam) - 1.0
    if gm1 == 0.0:
        raise ValueError("GAM = 1 with NINTVAR = 1: P = A rho is isothermal and "
                         "A rho^(GAM-1)/(GAM-1) is undefined; no internal energy")
    return a * np.asarray(dump.rho, dtype=np.float64) ** gm1 / gm1


def dump_velocities(dump: object) -> np.ndarray:
    """Velocities at the dump's positions (n, 3) [length/time].

    The coordinate velocities ``ux, uy, uz`` when any is nonzero (they are synchronous with
    the positions); otherwise the leapfrog ``vx, vy, vz`` (half a step ahead), all a dump of
    StarCrash 1.0 that never stored u may have.
    """
    uvel = np.column_stack([np.asarray(getattr(dump, c), dtype=np.float64)
                            for c in ("ux", "uy", "uz")])
    if np.any(uvel != 0.0):
        return uvel
    return np.column_stack([np.asarray(getattr(dump, c), dtype=np.float64)
                            for c in ("vx", "vy", "vz")])


def _ptmass_table(ptmass: np.ndarray | None) -> np.ndarray:
    if ptmass is None:
        return np.zeros((0, len(PTMASS_COLUMNS)))
    pt = np.asarray(ptmass, dtype=np.float64)
    if pt.size == 0:
        return np.zeros((0, len(PTMASS_COLUMNS)))
    pt = np.atleast_2d(pt)
    if pt.ndim != 2 or pt.shape[1] != len(PTMASS_COLUMNS):
        raise ValueError(f"ptmass has shape {pt.shape}, expected (k, {len(PTMASS_COLUMNS)}): "
                         f"columns {', '.join(PTMASS_COLUMNS)}")
    return pt


def ptmass_potential(ptmass: np.ndarray, pos: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Gravitational potential at each point mass from the gas and the other point masses.

    Direct summation with Plummer softening by the point mass's softening length h:
    phi_j = -sum_i m_i/sqrt(d_ij^2 + h_j^2) (G = 1). A dump does not store the potential of
    its point masses; this is an estimate of it (the core's softening kernel may differ
    within h, which matters little for a point mass deep in the remnant).

    Parameters
    ----------
    ptmass : ndarray
        (k, 8) point masses: m, x, y, z, vx, vy, vz, h.
    pos : ndarray
        (n, 3) gas positions [length].
    m : ndarray
        (n,) gas masses [mass].

    Returns
    -------
    ndarray
        (k,) potential [length^2/time^2].
    """
    pt = _ptmass_table(ptmass)
    pos = np.asarray(pos, dtype=np.float64)
    m = np.asarray(m, dtype=np.float64)
    phi = np.zeros(pt.shape[0])
    for j in range(pt.shape[0]):
        h2 = pt[j, 7] ** 2
        d2 = ((pos - pt[j, 1:4]) ** 2).sum(axis=1)
        phi[j] = -float(np.sum(m / np.sqrt(d2 + h2))) if m.size else 0.0
        others = np.arange(pt.shape[0]) != j
        if np.any(others):
            d2p = ((pt[others, 1:4] - pt[j, 1:4]) ** 2).sum(axis=1)
            phi[j] -= float(np.sum(pt[others, 0] / np.sqrt(d2p + h2)))
    return phi


def _rotation_profile(rel: np.ndarray, vrel: np.ndarray, m: np.ndarray, spin: np.ndarray,
                      nbins: int, rmax: float | None) -> RotationProfile:
    jmag = float(np.sqrt(np.sum(spin**2)))
    # a remnant without spin has no axis of its own: measure about z
    axis = spin / jmag if jmag > 0 else np.array([0.0, 0.0, 1.0])
    along = rel @ axis
    perp = rel - along[:, None] * axis[None, :]
    rperp2 = (perp**2).sum(axis=1)
    rperp = np.sqrt(rperp2)
    lz = np.cross(rel, vrel) @ axis
    top = float(rperp.max()) if rmax is None and rperp.size else float(rmax or 0.0)
    if not top > 0:
        top = 1.0   # a remnant on its axis (one particle, or none): any scale will do
    edges = np.linspace(0.0, top, nbins + 1)
    which = np.clip(np.digitize(rperp, edges) - 1, 0, nbins - 1)
    inside = rperp <= top
    num = np.bincount(which[inside], weights=(m * lz)[inside], minlength=nbins)
    den = np.bincount(which[inside], weights=(m * rperp2)[inside], minlength=nbins)
    mass = np.bincount(which[inside], weights=m[inside], minlength=nbins)
    with np.errstate(invalid="ignore", divide="ignore"):
        omega = np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)
    return RotationProfile(edges=edges, r=0.5 * (edges[1:] + edges[:-1]), omega=omega,
                           mass=mass, axis=axis)


def bound_mass_split(pos: np.ndarray, vel: np.ndarray, m: np.ndarray, phi: np.ndarray,
                     u: np.ndarray, *, ptmass: np.ndarray | None = None,
                     ptmass_phi: np.ndarray | None = None, max_iter: int = BOUND_MAX_ITER,
                     nbins: int = 20, rmax: float | None = None) -> RemnantState:
    """Split a particle set into the material bound to the remnant and the ejecta.

    A particle is unbound when its energy per unit mass in the rest frame of the remnant,
    0.5 |v - v_cm|^2 + phi + u, is >= 0. The remnant's centre-of-mass velocity v_cm depends
    on which particles are bound, so the split is iterated: start with everything bound,
    compute the centre of mass of the bound material (gas and point masses), classify every
    particle, and repeat until the bound set stops changing (at most ``max_iter`` passes;
    ``converged`` says whether it did). Point masses take part with u = 0 and their given
    potential.

    Parameters
    ----------
    pos, vel : ndarray
        (n, 3) gas positions [length] and velocities [length/time] (synchronous with pos).
    m : ndarray
        (n,) gas masses [mass].
    phi : ndarray
        (n,) gravitational potential per unit mass [length^2/time^2] (G = 1), that of all
        the material (gas and point masses).
    u : ndarray
        (n,) specific internal energy [length^2/time^2].
    ptmass : ndarray, optional
        (k, 8) point masses: m, x, y, z, vx, vy, vz, softening h.
    ptmass_phi : ndarray, optional
        (k,) potential at the point masses [length^2/time^2]; required when k > 0 (see
        :func:`ptmass_potential` for an estimate).
    max_iter : int
        Cap on the passes of the iteration.
    nbins : int
        Shells of the rotation profile.
    rmax : float, optional
        Outer cylindrical radius of the rotation profile [length] (default: the largest
        distance of bound material from the spin axis).

    Returns
    -------
    RemnantState
        Membership, masses, remnant centre of mass, R90, spin and Omega(R_perp).

    Raises
    ------
    ValueError
        For arrays of mismatched shapes, point masses without their potential, or
        ``max_iter`` < 1 or ``nbins`` < 1.
    """
    pos = np.asarray(pos, dtype=np.float64)
    vel = np.asarray(vel, dtype=np.float64)
    m = np.asarray(m, dtype=np.float64)
    phi = np.asarray(phi, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    n = m.size
    if pos.shape != (n, 3) or vel.shape != (n, 3) or phi.shape != (n,) or u.shape != (n,):
        raise ValueError(f"shapes: pos {pos.shape}, vel {vel.shape}, m {m.shape}, phi "
                         f"{phi.shape}, u {u.shape}; expected (n, 3) (n, 3) (n,) (n,) (n,)")
    if max_iter < 1 or nbins < 1:
        raise ValueError(f"max_iter={max_iter} and nbins={nbins} must be >= 1")
    pt = _ptmass_table(ptmass)
    k = pt.shape[0]
    if k and ptmass_phi is None:
        raise ValueError(f"{k} point masses but no ptmass_phi: their potential must be given "
                         f"(ptmass_potential estimates it)")
    pphi = np.zeros(k) if k == 0 else np.asarray(ptmass_phi, dtype=np.float64).reshape(-1)
    if pphi.shape != (k,):
        raise ValueError(f"ptmass_phi has shape {pphi.shape}, expected ({k},)")

    # all the material in one set: gas first, then the point masses (u = 0)
    allpos = np.concatenate([pos, pt[:, 1:4]])
    allvel = np.concatenate([vel, pt[:, 4:7]])
    allm = np.concatenate([m, pt[:, 0]])
    bind = np.concatenate([phi + u, pphi])   # energy per mass apart from the kinetic term
    bound = np.ones(n + k, dtype=bool)
    converged = False
    iterations = 0
    com = vcom = np.full(3, np.nan)
    while iterations < max_iter:
        iterations += 1
        mb = float(allm[bound].sum())
        if not mb > 0:
            # nothing left bound: no remnant, and no frame to iterate in
            bound[:] = False
            com = vcom = np.full(3, np.nan)
            converged = True
            break
        com = (allpos[bound] * allm[bound, None]).sum(axis=0) / mb
        vcom = (allvel[bound] * allm[bound, None]).sum(axis=0) / mb
        energy = 0.5 * ((allvel - vcom) ** 2).sum(axis=1) + bind
        new = energy < 0.0
        if np.array_equal(new, bound):
            converged = True
            break
        bound = new
    else:
        # the cap was reached: the last set is reported with the centre of mass of its own
        mb = float(allm[bound].sum())
        if mb > 0:
            com = (allpos[bound] * allm[bound, None]).sum(axis=0) / mb
            vcom = (allvel[bound] * allm[bound, None]).sum(axis=0) / mb

    gas_bound = bound[:n].copy()
    pt_bound = bound[n:].copy()
    gas_mass = float(m.sum())
    bm = float(m[gas_bound].sum())
    # the ejecta summed over the complement: bound + unbound is the gas mass to round-off
    um = float(m[~gas_bound].sum())
    pbm = float(pt[pt_bound, 0].sum())
    pum = float(pt[~pt_bound, 0].sum())
    remnant = bm + pbm

    rel = allpos[bound] - com
    vrel = allvel[bound] - vcom
    mrem = allm[bound]
    if mrem.size and remnant > 0:
        r90 = mass_radius(allpos[bound], mrem, centre=com)
        spin = (mrem[:, None] * np.cross(rel, vrel)).sum(axis=0)
    else:
        r90 = float("nan")
        spin = np.zeros(3)
    rotation = _rotation_profile(rel, vrel, mrem, spin, nbins, rmax)
    return RemnantState(bound=gas_bound, ptmass_bound=pt_bound, bound_mass=bm, unbound_mass=um,
                        gas_mass=gas_mass, ptmass_bound_mass=pbm, ptmass_unbound_mass=pum,
                        remnant_mass=remnant, com=com, vcom=vcom, r90=r90, spin=spin,
                        rotation=rotation, iterations=iterations, converged=converged)


def remnant_state(dump: object, *, ptmass_phi: np.ndarray | None = None,
                  max_iter: int = BOUND_MAX_ITER, nbins: int = 20,
                  rmax: float | None = None) -> RemnantState:
    """:func:`bound_mass_split` of a dump (``starcrash.io.Dump``), in code units.

    Velocities from :func:`dump_velocities`, u from :func:`specific_internal_energy`, phi the
    dump's ``grpot``; the point masses of ``dump.ptmass`` (when the dump has any) with the
    potential ``ptmass_phi``, by default estimated with :func:`ptmass_potential`.
    """
    pos = np.column_stack([np.asarray(getattr(dump, c), dtype=np.float64) for c in "xyz"])
    m = np.asarray(dump.am, dtype=np.float64)
    pt = _ptmass_table(getattr(dump, "ptmass", None))
    if pt.shape[0] and ptmass_phi is None:
        ptmass_phi = ptmass_potential(pt, pos, m)
    return bound_mass_split(pos, dump_velocities(dump), m, np.asarray(dump.grpot),
                            specific_internal_energy(dump), ptmass=pt, ptmass_phi=ptmass_phi,
                            max_iter=max_iter, nbins=nbins, rmax=rmax)


@dataclass
class RemnantHistory:
    """:func:`remnant_state` of every outNNN.sph of a run folder, in time order (code units).

    ``files`` the dump paths; ``t`` times; ``bound_mass``, ``unbound_mass`` bound gas and
    ejecta [mass] (summing to the gas mass); ``remnant_mass`` bound gas + bound point masses
    [mass]; ``r90`` radius holding 90% of the remnant [length]; ``spin`` |J| of the remnant
    [mass length^2/time]; ``converged``, ``iterations`` of each split; ``munit`` [g] and
    ``runit`` [cm] of the last dump (0 when it does not record them).
    """

    files: list[str]
    t: np.ndarray
    bound_mass: np.ndarray
    unbound_mass: np.ndarray
    remnant_mass: np.ndarray
    r90: np.ndarray
    spin: np.ndarray
    converged: np.ndarray
    iterations: np.ndarray
    munit: float = 0.0
    runit: float = 0.0

    def as_dict(self) -> dict[str, object]:
        """Plain lists and floats for JSON; a NaN (no remnant: R90 undefined) becomes None."""
        def clean(a: np.ndarray) -> list:
            return [None if isinstance(v, float) and not math.isfinite(v) else v
                    for v in a.tolist()]

        return {"files": list(self.files), "t": clean(self.t),
                "bound_mass": clean(self.bound_mass), "unbound_mass": clean(self.unbound_mass),
                "remnant_mass": clean(self.remnant_mass), "r90": clean(self.r90),
                "spin": clean(self.spin), "converged": self.converged.tolist(),
                "iterations": self.iterations.tolist(), "munit": self.munit,
                "runit": self.runit}


def remnant_history(folder: PathLike, *, max_iter: int = BOUND_MAX_ITER) -> RemnantHistory:
    """Bound, unbound and remnant mass, R90 and |J| for each outNNN.sph of a run folder.

    Raises
    ------
    RemnantError
        When ``folder`` is not a directory or holds no outNNN.sph (the message names it).
    starcrash.io.DumpError
        For a dump that cannot be read.
    """
    from pathlib import Path

    from . import io as scio

    d = Path(os.fspath(folder))
    if not d.is_dir():
        raise RemnantError(f"{d}: not a directory")
    paths = scio.iter_dumps(d)
    if not paths:
        raise RemnantError(f"{d}: no outNNN.sph dumps")
    rows = []
    munit = runit = 0.0
    for p in paths:
        dump = scio.read_dump(p)
        s = remnant_state(dump, max_iter=max_iter)
        rows.append((float(dump.t), s.bound_mass, s.unbound_mass, s.remnant_mass, s.r90,
                     s.spin_magnitude, s.converged, s.iterations))
        munit = float(getattr(dump, "munit", 0.0) or 0.0)
        runit = float(getattr(dump, "runit", 0.0) or 0.0)
    cols = list(zip(*rows, strict=True))
    return RemnantHistory(files=[str(p) for p in paths], t=np.array(cols[0]),
                          bound_mass=np.array(cols[1]), unbound_mass=np.array(cols[2]),
                          remnant_mass=np.array(cols[3]), r90=np.array(cols[4]),
                          spin=np.array(cols[5]), converged=np.array(cols[6], dtype=bool),
                          iterations=np.array(cols[7], dtype=np.int64), munit=munit,
                          runit=runit)


# ---------------------------------------------------------------------------------------------
# Equation of state and a relaxed star against its stellar-evolution profile
# ---------------------------------------------------------------------------------------------

#: CODATA 2018 constants in cgs, as fortran/eos.f90 uses them.
G_CGS = 6.67430e-8
K_BOLTZMANN_CGS = 1.380649e-16
AMU_CGS = 1.66053906660e-24
A_RAD_CGS = 7.565733250e-15


@dataclass
class CodeUnits:
    """The G = 1 code units of MUNIT [g] and RUNIT [cm] (density, pressure, specific energy,
    time in cgs), and the gas and radiation constants k/m_u [code energy/K] and a [code
    pressure/K^4] in them."""

    munit: float
    runit: float

    @property
    def density(self) -> float:
        return self.munit / self.runit**3

    @property
    def pressure(self) -> float:
        return G_CGS * self.munit**2 / self.runit**4

    @property
    def energy(self) -> float:
        return G_CGS * self.munit / self.runit

    @property
    def time(self) -> float:
        return math.sqrt(self.runit**3 / (G_CGS * self.munit))

    @property
    def gas_constant(self) -> float:
        return K_BOLTZMANN_CGS / (AMU_CGS * self.energy)

    @property
    def radiation_constant(self) -> float:
        return A_RAD_CGS / self.pressure


def gas_radiation_temperature(rho: np.ndarray, u: np.ndarray, mu: np.ndarray,
                              units: CodeUnits) -> np.ndarray:
    """T [K] of ideal gas + radiation from rho and u (code units) and mu: the root of
    (3/2)(k/(mu m_u)) T + a T^4/rho = u by Newton's method from the right, as the core does
    (the function is convex, so the iterates fall monotonically onto the root)."""
    rho = np.asarray(rho, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    c1 = 1.5 * units.gas_constant / np.asarray(mu, dtype=np.float64)
    c2 = units.radiation_constant / rho
    t = np.minimum(u / c1, (u / c2) ** 0.25)
    for _ in range(200):
        step = (c1 * t + c2 * t**4 - u) / (c1 + 4.0 * c2 * t**3)
        t = t - np.maximum(step, 0.0)
        if np.all(step <= 4e-16 * t):
            break
    return t


def dump_pressure(dump: object) -> np.ndarray:
    """The pressure of every particle of a dump [code units]: A rho^GAM (NINTVAR = 1),
    (GAM - 1) rho u (NINTVAR = 2, NEOS = 0) or gas + radiation (NEOS = 1)."""
    rho = np.asarray(dump.rho, dtype=np.float64)
    a = np.asarray(dump.a, dtype=np.float64)
    if int(getattr(dump, "nintvar", 1)) != 2:
        return a * rho ** float(dump.gam)
    if int(getattr(dump, "neos", 0)) == 0:
        return (float(dump.gam) - 1.0) * rho * a
    units = CodeUnits(float(dump.munit), float(dump.runit))
    mu = np.asarray(dump.molweight, dtype=np.float64)
    t = gas_radiation_temperature(rho, a, mu, units)
    return rho * units.gas_constant * t / mu + units.radiation_constant * t**4 / 3.0


@dataclass
class ProfileComparison:
    """A star of SPH particles against the profile it was built from (code units).

    ``r`` radius of every particle from the centre of mass; ``rho``, ``pressure`` the SPH values;
    ``rho_profile``, ``pressure_profile`` the profile's at the same radius; ``radius`` the star's
    radius; ``rms_rho``, ``rms_pressure`` the rms relative deviations over the particles with
    rmin < r/R < rmax (the window), ``r90`` the radius enclosing 90% of the mass.
    """

    r: np.ndarray
    rho: np.ndarray
    pressure: np.ndarray
    rho_profile: np.ndarray
    pressure_profile: np.ndarray
    radius: float
    window: tuple[float, float]
    rms_rho: float
    rms_pressure: float
    r90: float


def mass_radius(pos: np.ndarray, m: np.ndarray, fraction: float = 0.9,
                centre: np.ndarray | None = None) -> float:
    """The smallest particle radius about ``centre`` (default: the centre of mass) whose sphere
    encloses ``fraction`` of the mass."""
    c = centre_of_mass(pos, m) if centre is None else centre
    r = np.linalg.norm(pos - c, axis=1)
    order = np.argsort(r)
    cum = np.cumsum(m[order])
    return float(r[order][np.searchsorted(cum, fraction * cum[-1])])


def compare_to_profile(dump: object, profile: object, rmin: float = 0.05,
                       rmax: float = 0.9) -> ProfileComparison:
    """The density and pressure of a dump's star against a :class:`starcrash.mesa.MesaProfile`
    (interpolated in radius, in the dump's MUNIT and RUNIT), with the rms relative deviations over
    rmin < r/R < rmax (the issue's test window: the centre and the unresolved surface layers are
    outside it)."""
    units = CodeUnits(float(getattr(dump, "munit", 1.9891e33)),
                      float(getattr(dump, "runit", 6.9599e10)))
    pos = np.column_stack((dump.x, dump.y, dump.z))
    m = np.asarray(dump.am, dtype=np.float64)
    r = np.linalg.norm(pos - centre_of_mass(pos, m), axis=1)
    rp = np.asarray(profile.radius_cm) / units.runit
    rho_p = np.interp(r, rp, np.asarray(profile.rho) / units.density)
    p_p = np.interp(r, rp, np.asarray(profile.pressure) / units.pressure)
    radius = float(profile.star_radius_cm) / units.runit
    rho = np.asarray(dump.rho, dtype=np.float64)
    pres = dump_pressure(dump)
    sel = (r > rmin * radius) & (r < rmax * radius)
    if not sel.any():
        raise ValueError(f"no particle between {rmin} and {rmax} of the radius {radius:.4g}")
    return ProfileComparison(
        r=r, rho=rho, pressure=pres, rho_profile=rho_p, pressure_profile=p_p, radius=radius,
        window=(rmin, rmax),
        rms_rho=float(np.sqrt(np.mean((rho[sel] / rho_p[sel] - 1.0) ** 2))),
        rms_pressure=float(np.sqrt(np.mean((pres[sel] / p_p[sel] - 1.0) ** 2))),
        r90=mass_radius(pos, m))


def virial_ratio(dump: object) -> float:
    """(3 int P dV + W + 2T)/|W| of a dump, with the pressure of its own equation of state
    (:func:`dump_pressure`; 3 int P dV = 3 sum m P/rho), W = sum m GRPOT/2 and T from the
    coordinate velocities (:func:`dump_velocities`): 0 for a star in equilibrium."""
    m = np.asarray(dump.am, dtype=np.float64)
    w = 0.5 * float(np.sum(m * np.asarray(dump.grpot, dtype=np.float64)))
    v = dump_velocities(dump)
    t = 0.5 * float(np.sum(m[:, None] * v**2))
    pv = float(np.sum(m * dump_pressure(dump) / np.asarray(dump.rho, dtype=np.float64)))
    return (3.0 * pv + w + 2.0 * t) / abs(w)
