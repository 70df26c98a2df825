"""starcrash.mesa: the two genuine MESA profiles of shared/data/mesa read into cgs (values of
the data README, mass integral, hydrostatic equilibrium), and every kind of bad file refused
with one line naming the file, the line and the column."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from conftest import missing_precondition, shared_dir
from starcrash import mesa

# CODATA 2018 (MESA r22.05.1); MESA r12778 used 6.67428e-8, 3e-6 away: far inside the
# hydrostatic tolerance below.
G_CGS = 6.67430e-8

SUN = "sun_like_1Msun_4.79Gyr.profile.data"
MS2 = "ms_2Msun_148Myr.profile.data"


def mesa_file(name: str) -> Path:
    path = shared_dir() / "data" / "mesa" / name
    if not path.is_file():
        missing_precondition(f"MESA profile {path} not found (set STARCRASH_SHARED)")
    return path


def _sig(value: float, digits: int) -> str:
    return f"{value:.{digits}g}"


# The data README's numbers, with the digits it gives them to: (mass [Msun], R [Rsun],
# centre rho [g/cm^3], centre T [K], centre X, zones).
README = {
    SUN: (("0.99985", 5), ("1.005", 4), ("154", 3), ("1.58e+07", 3), ("0.33", 2), 472),
    MS2: (("2", 4), ("1.722", 4), ("63.5", 3), ("2.13e+07", 3), ("0.634", 3), 862),
}


# Validation V102 (README)
@pytest.mark.parametrize("name", [SUN, MS2])
def test_readme_values(name: str) -> None:
    """Star mass, radius, centre density, temperature and X equal the README's values to the
    digits it quotes (its rounding is the tolerance)."""
    p = mesa.read_mesa_profile(mesa_file(name))
    (ms, dm), (rs, dr), (rhoc, drho), (tc, dt), (xc, dx), nz = README[name]
    assert p.nzones == nz
    assert _sig(p.star_mass_g / p.msun_g, dm) == ms
    assert _sig(p.star_radius_cm / p.rsun_cm, dr) == rs
    assert _sig(p.rho[0], drho) == rhoc
    assert _sig(p.temperature[0], dt) == tc
    assert _sig(p.x_h[0], dx) == xc
    # centre first: enclosed mass and radius rise outward, the surface holds the whole star
    assert np.all(np.diff(p.mass_g) > 0) and np.all(np.diff(p.radius_cm) > 0)
    assert p.mass_g[-1] == pytest.approx(p.star_mass_g, rel=1e-12)
    # abundances: X + Y + Z = 1 to the 1e-6 MESA keeps its mass fractions normalised to
    total = p.x_h + p.y_he + p.z_metals
    assert np.max(np.abs(total - 1.0)) < 1e-6


def test_solar_constants() -> None:
    """The old file has no msun/rsun: r12778's values; the new file's header values are used."""
    old = mesa.read_mesa_profile(mesa_file(SUN))
    assert old.msun_g == 1.9892e33 and old.rsun_cm == 6.9598e10
    new = mesa.read_mesa_profile(mesa_file(MS2))
    assert new.msun_g == new.header["msun"] and new.rsun_cm == new.header["rsun"]
    assert new.msun_g != old.msun_g
    # the header's strings stay strings
    assert new.header["version_number"] == "r22.05.1"


# Validation V102 (README)
@pytest.mark.parametrize("name", [SUN, MS2])
def test_mass_integral(name: str) -> None:
    """sum 4 pi/3 (r_k^3 - r_{k-1}^3) rho_k (the integral of 4 pi r^2 rho dr with MESA's zone
    density, constant over a zone) equals the mass column at every face to 1e-7 relative.

    MESA's zone density is dm/dV, so the sum reproduces the enclosed mass up to the round-off
    of the printed values (worst found: 7e-9). A wrong solar radius (e.g. 6.957e10 cm instead
    of r12778's 6.9598e10 for the old file) would be 1.2e-3 off."""
    p = mesa.read_mesa_profile(mesa_file(name))
    r_in = np.concatenate([[0.0], p.radius_cm[:-1]])
    shells = 4.0 * math.pi / 3.0 * (p.radius_cm**3 - r_in**3) * p.rho
    enclosed = np.cumsum(shells)
    assert np.max(np.abs(enclosed / p.mass_g - 1.0)) < 1e-7


# Validation V102 (README)
@pytest.mark.parametrize("name", [SUN, MS2])
def test_hydrostatic_equilibrium(name: str) -> None:
    """dP/dr = -G m rho/r^2 across every face inside the star, written with dm = 4 pi r^2 rho dr
    as dP/dm = -G m/(4 pi r^4) at the face, dm the mean mass of the two zones (MESA's own
    difference form), to 1e-4 relative where P > 1e-6 P_centre.

    Both models are in hydrostatic equilibrium to better than 3e-6 there (the 3e-6 of the old
    file is r12778's G = 6.67428e-8); the layers above, near the photosphere, are left out
    (7e-4 there from the atmosphere boundary and the round-off of tiny zone masses)."""
    p = mesa.read_mesa_profile(mesa_file(name))
    m, r, pres = p.mass_g, p.radius_cm, p.pressure
    dm = np.diff(np.concatenate([[0.0], m]))
    dm_face = 0.5 * (dm[:-1] + dm[1:])
    lhs = np.diff(pres) / dm_face
    rhs = -G_CGS * m[:-1] / (4.0 * math.pi * r[:-1] ** 4)
    interior = pres[:-1] > 1e-6 * pres[0]
    assert interior.sum() > 0.5 * interior.size
    assert np.max(np.abs(lhs[interior] / rhs[interior] - 1.0)) < 1e-4


def test_mean_molecular_weight() -> None:
    """mu = 1/(2X + 3Y/4 + Z/2): pure H 1/2, pure He 4/3; the Sun-like centre (X = 0.33) is
    heavier than its envelope; every zone lies between 1/2 and 2 (pure metals)."""
    assert mesa.mean_molecular_weight(1.0, 0.0, 0.0) == pytest.approx(0.5, rel=1e-15)
    assert mesa.mean_molecular_weight(0.0, 1.0, 0.0) == pytest.approx(4.0 / 3.0, rel=1e-15)
    p = mesa.read_mesa_profile(mesa_file(SUN))
    mu = p.mean_molecular_weight()
    expect = 1.0 / (2 * p.x_h[0] + 0.75 * p.y_he[0] + 0.5 * p.z_metals[0])
    assert mu[0] == pytest.approx(expect, rel=1e-14)
    assert mu[0] > mu[-1] + 0.2
    assert np.all((mu > 0.5) & (mu < 2.0))


# ---------------------------------------------------------------------------------------------
# bad files
# ---------------------------------------------------------------------------------------------


def _lines(name: str) -> list[str]:
    return mesa_file(name).read_text().splitlines()


def _write(path: Path, lines: list[str]) -> Path:
    path.write_text("\n".join(lines) + "\n")
    return path


def _set_field(lines: list[str], lineno: int, column: str, value: str) -> list[str]:
    """A copy of ``lines`` with ``column`` of the 1-based line ``lineno`` set to ``value``."""
    out = list(lines)
    j = out[5].split().index(column)
    fields = out[lineno - 1].split()
    fields[j] = value
    out[lineno - 1] = "".join(f"{f:>40}" for f in fields)
    return out


def _rename_column(lines: list[str], old: str, new: str) -> list[str]:
    out = list(lines)
    names = out[5].split()
    names[names.index(old)] = new
    out[5] = "".join(f"{n:>40}" for n in names)
    return out


def _refused(path: Path, *words: str) -> str:
    with pytest.raises(mesa.MesaProfileError) as info:
        mesa.read_mesa_profile(path)
    msg = str(info.value)
    assert "\n" not in msg, msg
    assert msg.startswith(str(path)), msg
    for w in words:
        assert w in msg, msg
    return msg


def test_missing_file(tmp_path: Path) -> None:
    _refused(tmp_path / "profile9.data", "no such file")


def test_too_few_lines(tmp_path: Path) -> None:
    _refused(_write(tmp_path / "p.data", _lines(SUN)[:6]), "truncated", "6 lines")


def test_row_cut_short(tmp_path: Path) -> None:
    """A file cut in the middle of its last row: that line, too few fields."""
    lines = _lines(MS2)
    lines[-1] = lines[-1][: len(lines[-1]) // 2]
    _refused(_write(tmp_path / "p.data", lines), f"line {len(lines)}", "too few fields",
             "truncated")


def test_rows_missing(tmp_path: Path) -> None:
    """Whole rows lost at the end: fewer zones than the header's num_zones."""
    lines = _lines(MS2)[:-100]
    _refused(_write(tmp_path / "p.data", lines), f"line {len(lines)}", "num_zones = 862",
             "truncated")


@pytest.mark.parametrize("name, columns, what", [
    (SUN, ("mass",), "mass"),
    (MS2, ("mass", "q"), "mass"),
    (SUN, ("radius",), "radius"),
    (MS2, ("logR",), "radius"),
    (SUN, ("logRho",), "density"),
    (MS2, ("logP",), "pressure"),
    (SUN, ("pressure",), "pressure"),
])
# Validation V102 (README)
def test_missing_column(tmp_path: Path, name: str, columns: tuple[str, ...], what: str) -> None:
    lines = _lines(name)
    for c in columns:
        lines = _rename_column(lines, c, f"not_{c}")
    _refused(_write(tmp_path / "p.data", lines), "line 6", f"no {what} column")


def test_q_instead_of_mass(tmp_path: Path) -> None:
    """Without ``mass`` the 2 Msun file falls back to q times the header's star_mass: the same
    masses to the 1e-12 relative round-off of q = m/M printed to 16 digits."""
    good = mesa.read_mesa_profile(mesa_file(MS2))
    alt = mesa.read_mesa_profile(_write(tmp_path / "p.data",
                                        _rename_column(_lines(MS2), "mass", "other")))
    assert alt.sources["mass"] == "q"
    np.testing.assert_allclose(alt.mass_g, good.mass_g, rtol=1e-12)


@pytest.mark.parametrize("name, lineno, column, value, words", [
    (MS2, 100, "logRho", "abc", ("non-numeric", "'abc'")),
    (SUN, 300, "logT", "1.0E+0x", ("non-numeric",)),
    (SUN, 50, "logT", "NaN", ("non-finite",)),
    (MS2, 60, "logP", "inf", ("non-finite",)),
    (SUN, 200, "pressure", "-5.0E+10", ("not positive",)),
    (SUN, 478, "mass", "-1.0E-08", ("not positive",)),
    (SUN, 40, "h1", "-0.2", ("negative mass fraction",)),
    (MS2, 9, "y_mass_fraction_He", "-1.0E-3", ("negative mass fraction",)),
    (SUN, 120, "radius", "2.0", ("not monotonic",)),
    (MS2, 400, "logR", "0.5", ("not monotonic",)),
    (MS2, 500, "mass", "2.5", ("not monotonic",)),
])
# Validation V102 (README)
def test_bad_value(tmp_path: Path, name: str, lineno: int, column: str, value: str,
                   words: tuple[str, ...]) -> None:
    """One bad value: the message names the file, its line and its column."""
    path = _write(tmp_path / "p.data", _set_field(_lines(name), lineno, column, value))
    _refused(path, f"line {lineno}", f"column '{column}'", *words)


def test_abundance_roundoff_accepted(tmp_path: Path) -> None:
    """A mass fraction of -1e-12 (MESA solver round-off) is read as 0, not refused."""
    path = _write(tmp_path / "p.data", _set_field(_lines(SUN), 40, "h1", "-1.0E-12"))
    p = mesa.read_mesa_profile(path)
    assert p.x_h[p.nzones - (40 - 6)] == 0.0
