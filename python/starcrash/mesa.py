"""Reader of MESA stellar-structure profiles (``profileN.data``), for setups from real stars.

A MESA profile is plain text:

* line 1: header column numbers, line 2: header names, line 3: header values (numbers or
  quoted strings), line 4: blank;
* line 5: column numbers, line 6: column names, then one row per zone, from the surface
  (row 1, line 7) to the centre.

The columns written depend on the run's ``profile_columns.list``, so every quantity is found
by name, with the common alternatives accepted (see :func:`read_mesa_profile`). In MESA's
staggered mesh the mass and radius of a zone are at its outer face and the density, pressure,
temperature and abundances are averages over the zone.

* :class:`MesaProfile` -- the profile in cgs, ordered from the centre to the surface.
* :func:`read_mesa_profile` -- read and check a file.
* :func:`mean_molecular_weight` -- mu of a fully ionised gas of given X, Y, Z.
* :class:`MesaProfileError` -- every problem with a file, as one line naming it.
"""

from __future__ import annotations

import os
import shlex
from dataclasses import dataclass, field
from typing import Union

import numpy as np

PathLike = Union[str, "os.PathLike[str]"]

__all__ = [
    "MESA_R12778_MSUN",
    "MESA_R12778_RSUN",
    "MesaProfile",
    "MesaProfileError",
    "mean_molecular_weight",
    "read_mesa_profile",
]

#: Solar mass [g] of MESA r12778 (and earlier releases), used when the header has no ``msun``.
MESA_R12778_MSUN = 1.9892e33
#: Solar radius [cm] of MESA r12778, used when the header has no ``rsun``.
MESA_R12778_RSUN = 6.9598e10

# Rows start at line 7 of the file (1-based): six header lines come first.
_FIRST_ROW_LINE = 7

# MESA's solver can leave abundances a little below zero (round-off of its corrections in
# burnt-out zones); such values are read as 0, anything more negative is refused.
_ABUNDANCE_ROUNDOFF = 1e-10


class MesaProfileError(ValueError):
    """A MESA profile that cannot be used; the one-line message names the file, and where it
    applies the line and the column."""


@dataclass
class MesaProfile:
    """A MESA profile in cgs units, every array ordered from the centre to the surface.

    Attributes
    ----------
    path : str
        The file read.
    header : dict
        Header name -> value (int, float or str) of lines 2 and 3.
    columns : tuple of str
        The column names of line 6, in file order.
    mass_g : ndarray
        Mass enclosed by the outer face of each zone [g].
    radius_cm : ndarray
        Radius of the outer face of each zone [cm].
    rho : ndarray
        Zone density [g cm^-3].
    pressure : ndarray
        Zone pressure [dyn cm^-2].
    temperature : ndarray or None
        Zone temperature [K]; None when the file has no temperature column.
    x_h, y_he, z_metals : ndarray or None
        Mass fractions of hydrogen, helium and everything heavier [dimensionless]; None when
        the file does not give them (``z_metals`` is 1 - X - Y when only X and Y are given).
    star_mass_g : float
        Total mass [g]: the header's ``star_mass``, else the mass of the surface zone.
    star_radius_cm : float
        Radius of the outer face of the surface zone [cm].
    msun_g, rsun_cm : float
        The solar mass [g] and radius [cm] used to convert the file's solar units.
    sources : dict
        Quantity -> the column it was read from (e.g. 'radius': 'logR', 'y_he': 'he4+he3',
        'z_metals': '1-X-Y').
    """

    path: str
    header: dict[str, int | float | str]
    columns: tuple[str, ...]
    mass_g: np.ndarray
    radius_cm: np.ndarray
    rho: np.ndarray
    pressure: np.ndarray
    temperature: np.ndarray | None
    x_h: np.ndarray | None
    y_he: np.ndarray | None
    z_metals: np.ndarray | None
    star_mass_g: float
    star_radius_cm: float
    msun_g: float = MESA_R12778_MSUN
    rsun_cm: float = MESA_R12778_RSUN
    sources: dict[str, str] = field(default_factory=dict)

    @property
    def nzones(self) -> int:
        """Number of zones (rows of the file)."""
        return int(self.mass_g.size)

    def mean_molecular_weight(self) -> np.ndarray:
        """Mean molecular weight mu of full ionisation in each zone [dimensionless].

        Raises
        ------
        MesaProfileError
            When the file gives no hydrogen or helium mass fractions.
        """
        if self.x_h is None or self.y_he is None or self.z_metals is None:
            raise MesaProfileError(f"{self.path}: no hydrogen and helium mass fractions "
                                   f"(x_mass_fraction_H/h1/x, y_mass_fraction_He/he4/y), no mu")
        return mean_molecular_weight(self.x_h, self.y_he, self.z_metals)


def mean_molecular_weight(x: np.ndarray | float, y: np.ndarray | float,
                          z: np.ndarray | float) -> np.ndarray:
    """Mean molecular weight of a fully ionised gas, mu = 1/(2X + 3Y/4 + Z/2).

    Each hydrogen atom gives 2 particles per m_H, each helium 3 per 4 m_H, and a metal
    nucleus of mass A m_H about A/2 particles (its A/2 electrons, the nucleus neglected).

    Parameters
    ----------
    x, y, z : array_like
        Mass fractions of hydrogen, helium and metals [dimensionless].

    Returns
    -------
    ndarray
        mu [dimensionless] (0.5 for pure hydrogen, 4/3 for pure helium).
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    z = np.asarray(z, dtype=np.float64)
    return 1.0 / (2.0 * x + 0.75 * y + 0.5 * z)


# ---------------------------------------------------------------------------------------------


def _value(token: str) -> int | float | str:
    """A header value: int, float (E or Fortran D exponent), or the string itself."""
    try:
        return int(token)
    except ValueError:
        pass
    try:
        return float(token.replace("D", "E").replace("d", "e"))
    except ValueError:
        return token


def _header(p: str, lines: list[str]) -> dict[str, int | float | str]:
    try:
        names = shlex.split(lines[1])
        values = shlex.split(lines[2])
    except ValueError as exc:  # an unbalanced quote
        raise MesaProfileError(f"{p}: header lines 2-3 cannot be split: {exc}") from None
    if len(names) != len(values):
        raise MesaProfileError(f"{p}: line 3: {len(values)} header values for the "
                               f"{len(names)} header names of line 2")
    return {n: _value(v) for n, v in zip(names, values, strict=True)}


def _rows(p: str, lines: list[str], ncol: int) -> list[list[str]]:
    """The fields of every zone row; trailing blank lines are ignored, inner ones refused."""
    body = lines[_FIRST_ROW_LINE - 1:]
    while body and not body[-1].strip():
        body.pop()
    rows = []
    for i, line in enumerate(body):
        fields = line.split()
        if len(fields) != ncol:
            lineno = _FIRST_ROW_LINE + i
            what = "too few" if len(fields) < ncol else "too many"
            raise MesaProfileError(f"{p}: line {lineno}: {what} fields ({len(fields)} for the "
                                   f"{ncol} columns of line 6)"
                                   + (": truncated file" if len(fields) < ncol else ""))
        rows.append(fields)
    if not rows:
        raise MesaProfileError(f"{p}: truncated file: no zone rows after the column names of "
                               f"line 6")
    return rows


def _column(p: str, rows: list[list[str]], names: list[str], name: str) -> np.ndarray:
    """The column ``name`` as float64, file order; a non-numeric value names line and column."""
    j = names.index(name)
    try:
        return np.array([r[j] for r in rows], dtype=np.float64)
    except ValueError:
        for i, r in enumerate(rows):
            try:
                float(r[j])
            except ValueError:
                raise MesaProfileError(f"{p}: line {_FIRST_ROW_LINE + i}, column '{name}': "
                                       f"non-numeric value {r[j]!r}") from None
        raise


def _first(names: list[str], *candidates: str) -> str | None:
    for c in candidates:
        if c in names:
            return c
    return None


def _check_finite(p: str, values: np.ndarray, name: str) -> None:
    bad = np.nonzero(~np.isfinite(values))[0]
    if bad.size:
        i = int(bad[0])
        raise MesaProfileError(f"{p}: line {_FIRST_ROW_LINE + i}, column '{name}': non-finite "
                               f"value {float(values[i])!r}")


def _check_positive(p: str, values: np.ndarray, name: str, raw: np.ndarray) -> None:
    """``values`` (converted, file order) must be > 0; the message quotes the file's value."""
    bad = np.nonzero(~(values > 0))[0]
    if bad.size:
        i = int(bad[0])
        raise MesaProfileError(f"{p}: line {_FIRST_ROW_LINE + i}, column '{name}': value "
                               f"{float(raw[i])!r} is not positive")


def _linear_or_log(p: str, rows: list[list[str]], names: list[str], scale: float,
                   linear: tuple[str, ...], logs: tuple[str, ...], what: str,
                   required: bool) -> tuple[np.ndarray | None, str]:
    """A positive quantity from its first available linear or log10 column, times ``scale``."""
    name = _first(names, *linear)
    is_log = False
    if name is None:
        name = _first(names, *logs)
        is_log = True
    if name is None:
        if required:
            raise MesaProfileError(f"{p}: line 6: no {what} column (looked for "
                                   f"{', '.join(linear + logs)})")
        return None, ""
    raw = _column(p, rows, names, name)
    _check_finite(p, raw, name)
    values = scale * (10.0 ** raw if is_log else raw)
    # 10**logX can overflow to inf for absurd logs: refuse them as non-finite too
    _check_finite(p, values, name)
    _check_positive(p, values, name, raw)
    return values, name


def _abundance(p: str, rows: list[list[str]], names: list[str], name: str) -> np.ndarray:
    v = _column(p, rows, names, name)
    _check_finite(p, v, name)
    bad = np.nonzero(v < -_ABUNDANCE_ROUNDOFF)[0]
    if bad.size:
        i = int(bad[0])
        raise MesaProfileError(f"{p}: line {_FIRST_ROW_LINE + i}, column '{name}': negative "
                               f"mass fraction {float(v[i])!r}")
    return np.maximum(v, 0.0)


def _check_decreasing(p: str, values: np.ndarray, name: str, raw: np.ndarray) -> None:
    """File order runs from the surface inward: mass and radius must fall strictly."""
    bad = np.nonzero(~(np.diff(values) < 0))[0]
    if bad.size:
        i = int(bad[0]) + 1
        raise MesaProfileError(f"{p}: line {_FIRST_ROW_LINE + i}, column '{name}': not "
                               f"monotonic ({float(raw[i])!r} after {float(raw[i - 1])!r}; rows "
                               f"must run from the surface inward with decreasing {name})")


def read_mesa_profile(path: PathLike) -> MesaProfile:
    """Read a MESA ``profileN.data`` file into a :class:`MesaProfile` (cgs, centre first).

    Quantities are found by name, the first available alternative winning:

    * enclosed mass: ``mass`` [Msun]; or ``q`` (m/M) or ``xq`` (1 - m/M) with the header's
      ``star_mass`` [Msun];
    * radius: ``radius`` [Rsun], ``logR`` [log10 Rsun], ``radius_cm`` [cm], ``logR_cm``;
    * density: ``rho`` or ``density`` [g cm^-3], ``logRho``;
    * pressure: ``pressure`` [dyn cm^-2], ``logP``;
    * temperature (optional): ``temperature`` [K], ``logT``;
    * hydrogen (optional): ``x_mass_fraction_H``, ``h1``, ``x``;
    * helium (optional): ``y_mass_fraction_He``, ``he4`` (+ ``he3`` when present), ``y``;
    * metals (optional): ``z_mass_fraction_metals``, ``z``, else 1 - X - Y.

    Msun and Rsun are the header's ``msun`` [g] and ``rsun`` [cm] when present (newer MESA),
    else those of MESA r12778 (:data:`MESA_R12778_MSUN`, :data:`MESA_R12778_RSUN`).

    Parameters
    ----------
    path : str or os.PathLike
        The profile file.

    Returns
    -------
    MesaProfile
        Arrays ordered from the centre (index 0) to the surface.

    Raises
    ------
    MesaProfileError
        One line naming the file (and the line and column where it applies) for: a missing or
        unreadable file; a truncated one (fewer than 7 lines, a row with too few fields, fewer
        rows than the header's ``num_zones``); a missing mass, radius, density or pressure
        column; a non-numeric, non-finite or negative value; mass or radius not decreasing
        strictly from the surface inward.
    """
    p = os.fspath(path)
    try:
        with open(p, encoding="utf-8", errors="replace") as fh:
            text = fh.read()
    except FileNotFoundError:
        raise MesaProfileError(f"{p}: no such file") from None
    except OSError as exc:
        raise MesaProfileError(f"{p}: cannot read: {exc.strerror or exc}") from None
    lines = text.splitlines()
    if len(lines) < _FIRST_ROW_LINE:
        raise MesaProfileError(f"{p}: truncated file: {len(lines)} lines, a MESA profile has "
                               f"6 header lines and at least one zone row")
    header = _header(p, lines)
    names = lines[5].split()
    if not names:
        raise MesaProfileError(f"{p}: line 6: no column names")
    numbers = lines[4].split()
    if len(numbers) != len(names):
        raise MesaProfileError(f"{p}: line 5: {len(numbers)} column numbers for the "
                               f"{len(names)} column names of line 6")
    rows = _rows(p, lines, len(names))
    nz = header.get("num_zones")
    if isinstance(nz, int) and nz != len(rows):
        raise MesaProfileError(f"{p}: line {_FIRST_ROW_LINE + len(rows) - 1}: "
                               f"{len(rows)} zone rows but the header's num_zones = {nz}"
                               + (": truncated file" if len(rows) < nz else ""))

    msun = header.get("msun")
    msun = float(msun) if isinstance(msun, (int, float)) and msun > 0 else MESA_R12778_MSUN
    rsun = header.get("rsun")
    rsun = float(rsun) if isinstance(rsun, (int, float)) and rsun > 0 else MESA_R12778_RSUN
    sources: dict[str, str] = {}

    # enclosed mass
    star_mass_hdr = header.get("star_mass")
    star_mass_hdr = (float(star_mass_hdr) if isinstance(star_mass_hdr, (int, float))
                     else None)
    if "mass" in names:
        raw_m = _column(p, rows, names, "mass")
        _check_finite(p, raw_m, "mass")
        mass = raw_m * msun
        sources["mass"] = "mass"
    else:
        qname = _first(names, "q", "xq")
        if qname is None:
            raise MesaProfileError(f"{p}: line 6: no mass column (looked for mass, q, xq)")
        if star_mass_hdr is None or not star_mass_hdr > 0:
            raise MesaProfileError(f"{p}: line 3: column '{qname}' needs the header's "
                                   f"star_mass, which is missing or not positive")
        raw_m = _column(p, rows, names, qname)
        _check_finite(p, raw_m, qname)
        frac = raw_m if qname == "q" else 1.0 - raw_m
        mass = frac * star_mass_hdr * msun
        sources["mass"] = qname
    _check_positive(p, mass, sources["mass"], raw_m)
    _check_decreasing(p, mass, sources["mass"], raw_m)

    # radius: linear Rsun, log10 Rsun, then the cm forms
    rname = _first(names, "radius", "logR", "radius_cm", "logR_cm")
    if rname is None:
        raise MesaProfileError(f"{p}: line 6: no radius column (looked for radius, logR, "
                               f"radius_cm, logR_cm)")
    raw_r = _column(p, rows, names, rname)
    _check_finite(p, raw_r, rname)
    scale = rsun if rname in ("radius", "logR") else 1.0
    radius = scale * (10.0 ** raw_r if rname.startswith("log") else raw_r)
    _check_finite(p, radius, rname)
    _check_positive(p, radius, rname, raw_r)
    _check_decreasing(p, radius, rname, raw_r)
    sources["radius"] = rname

    rho, sources["rho"] = _linear_or_log(p, rows, names, 1.0, ("rho", "density"),
                                         ("logRho",), "density", True)
    pres, sources["pressure"] = _linear_or_log(p, rows, names, 1.0, ("pressure",), ("logP",),
                                               "pressure", True)
    temp, sources["temperature"] = _linear_or_log(p, rows, names, 1.0, ("temperature",),
                                                  ("logT",), "temperature", False)

    # composition
    xh = yhe = zm = None
    hname = _first(names, "x_mass_fraction_H", "h1", "x")
    if hname is not None:
        xh = _abundance(p, rows, names, hname)
        sources["x_h"] = hname
    yname = _first(names, "y_mass_fraction_He", "he4", "y")
    if yname is not None:
        yhe = _abundance(p, rows, names, yname)
        sources["y_he"] = yname
        if yname == "he4" and "he3" in names:
            yhe = yhe + _abundance(p, rows, names, "he3")
            sources["y_he"] = "he4+he3"
    zname = _first(names, "z_mass_fraction_metals", "z")
    if zname is not None:
        zm = _abundance(p, rows, names, zname)
        sources["z_metals"] = zname
    elif xh is not None and yhe is not None:
        # metals as the rest; round-off can make it a hair negative where Z is ~0
        zm = np.maximum(1.0 - xh - yhe, 0.0)
        sources["z_metals"] = "1-X-Y"

    def centre_first(a: np.ndarray | None) -> np.ndarray | None:
        return None if a is None else np.ascontiguousarray(a[::-1])

    star_mass = (star_mass_hdr * msun if star_mass_hdr is not None and star_mass_hdr > 0
                 else float(mass[0]))
    return MesaProfile(
        path=p, header=header, columns=tuple(names),
        mass_g=centre_first(mass), radius_cm=centre_first(radius), rho=centre_first(rho),
        pressure=centre_first(pres), temperature=centre_first(temp), x_h=centre_first(xh),
        y_he=centre_first(yhe), z_metals=centre_first(zm), star_mass_g=float(star_mass),
        star_radius_cm=float(radius[0]), msun_g=msun, rsun_cm=rsun, sources=sources)
