"""Single-star initial conditions: RAN1, POLY, SETUP1ES, SETUP1EM and the OPTHP2 guess.

Spec §9.1-§9.3, §9.5, §9.6, §11 B14-B17, P6 and Appendix B items 1-3, plus a
particle-by-particle comparison with the reference runs of the original code (the
``reference_dir`` fixture of conftest.py). Units are code units (G = 1,
AMNS = RNS = 1 unless stated).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from corehelp import core

NRGRID = 10000
F32_ULP_REL = 2.0**-23  # one float32 ulp, relative


def msg(raw: bytes) -> str:
    """Decode an f2py character result."""
    return raw.decode(errors="replace").strip()


def read_dump(path: Path) -> tuple[float, np.ndarray]:
    """Read a legacy float32 dump (spec §10.4): return T and the (N, 21) particle table.

    Columns: x y z am hp rho vx vy vz vxdot vydot vzdot a adot gx gy gz grpot ux uy uz.
    """
    raw = np.fromfile(path, dtype=np.uint8)
    assert raw[0:4].view("<i4")[0] == 148 and raw[152:156].view("<i4")[0] == 148
    npart = int(raw[4:8].view("<i4")[0])
    t = float(raw[4:152].view("<f4")[11])
    body = raw[156 : 156 + 92 * npart].view("<f4").reshape(npart, 23)
    markers = body[:, [0, 22]].view("<i4")
    assert (markers == 84).all()
    tail = raw[156 + 92 * npart :].view("<i4")
    assert tail[0] == 8 and tail[1] == npart and tail[3] == 8
    return t, body[:, 1:22].astype(np.float64)


def initial_positions(path: Path) -> np.ndarray:
    """Positions at t = 0 recovered from out000.sph, written after the first step.

    Leapfrog (spec §8.2, §8.3): v0 = 0, x1 = x0 + DT v_half and the dump holds
    v_3/2 = v_half + DT a1, with DT = T (the first step starts at T = 0). So
    x0 = x1 - T (v_3/2 - T a1), up to the CMADJ shift of that step (printed in
    log.txt, <= 4.2e-7) and the float32 rounding of the dump.
    """
    t, p = read_dump(path)
    vhalf = p[:, 6:9] - t * p[:, 9:12]
    return p[:, 0:3] - t * vhalf


# Reconstructed x0 agrees with our placement to 2.3e-7 (1es) and 1.3e-7 (1em);
# the bound covers the CMADJ shift (<= 4.2e-7) plus float32 rounding.
POSITION_TOL = 1.0e-6


# --------------------------------------------------------------------------- RAN1


# Validation V3 (README)
def test_ran1_first_ten_values() -> None:
    """Appendix B 1: IDUM = -2391 gives the spec's ten values, bit for bit in float32."""
    expected = np.array(
        [0.673658907, 0.746820927, 0.718177319, 0.406363219, 0.888053775,
         0.924545586, 0.953467250, 0.850714207, 0.838142574, 0.661916256],
        dtype=np.float32,
    )
    got = core().sc_ran1_sequence(-2391, 10)
    np.testing.assert_array_equal(got.astype(np.float32), expected)
    # P6: the values are float32 numbers held in float64.
    np.testing.assert_array_equal(got.astype(np.float32).astype(np.float64), got)


def test_ran1_reseed_restarts_sequence() -> None:
    """A seed <= 0 reinitialises the shuffle table: the same seed repeats the sequence."""
    first = core().sc_ran1_sequence(-2391, 200)
    again = core().sc_ran1_sequence(-2391, 200)
    np.testing.assert_array_equal(first, again)
    other = core().sc_ran1_sequence(-17, 200)
    assert not np.array_equal(first, other)
    assert (first > 0).all() and (first < 1).all()
    # Roughly uniform: the mean of 10^5 values is 1/2 within 5 sigma.
    many = core().sc_ran1_sequence(-2391, 100000)
    assert abs(many.mean() - 0.5) < 5 * np.sqrt(1 / 12 / many.size)


# --------------------------------------------------------------------------- POLY


# Validation V3 (README)
@pytest.mark.parametrize(
    ("npoly", "kref", "rho1ref"),
    [
        (1.0, 0.636616826, 0.785403669),
        (1.5, 0.424188107, 1.43046451),
        (3.0, 0.363939077, 12.9364710),
    ],
)
def test_poly_reference_values(npoly: float, kref: float, rho1ref: float) -> None:
    """§9.1 / Appendix B 2: K and rho(1) of the original for M = R = 1, NR = 10000.

    The original integrates in float64 and rounds K and rho to float32 (half an
    ulp, 2^-24 relative), so one float32 ulp (2^-23) is the tolerance; we observe
    exact agreement after rounding to float32.
    """
    rho, kpoly, ierr, err = core().sc_poly(npoly, 1.0, 1.0, NRGRID)
    assert ierr == 0, msg(err)
    assert kpoly == pytest.approx(kref, rel=F32_ULP_REL)
    assert rho[0] == pytest.approx(rho1ref, rel=F32_ULP_REL)
    assert rho[-1] == 0.0
    assert (rho[:-1] > 0).all() and (np.diff(rho) < 0).all()


def test_poly_n1_matches_analytic_profile() -> None:
    """n = 1: rho = (pi/4) sin(pi r)/(pi r), K = 2/pi, up to the outer-radius overshoot.

    X_s lies less than one grid step (7/9999 at most, relative 1e-4 of xi_1) past
    the zero, which sets the 1e-4 tolerances.
    """
    rho, kpoly, ierr, err = core().sc_poly(1.0, 1.0, 1.0, NRGRID)
    assert ierr == 0, msg(err)
    r = np.linspace(0.0, 1.0, NRGRID)
    exact = (np.pi / 4) * np.sinc(r)
    assert kpoly == pytest.approx(2 / np.pi, rel=1e-4)
    np.testing.assert_allclose(rho, exact, atol=1e-4 * rho[0])


def test_poly_scales_with_mass_and_radius() -> None:
    """rho scales as M/R^3 and K as R^2 (M/R^3)^(1 - 1/n) (checked for n = 1.5)."""
    rho1, k1, _, _ = core().sc_poly(1.5, 1.0, 1.0, NRGRID)
    rho2, k2, ierr, err = core().sc_poly(1.5, 2.0, 3.0, NRGRID)
    assert ierr == 0, msg(err)
    np.testing.assert_allclose(rho2, rho1 * 2.0 / 27.0, rtol=1e-12, atol=0)
    assert k2 == pytest.approx(k1 * 3.0**2 * (2.0 / 27.0) ** (1 - 1 / 1.5), rel=1e-12)


@pytest.mark.parametrize("npoly", [3.5, 4.0, 10.0])
def test_poly_without_surface_is_an_error(npoly: float) -> None:
    """§11 B14: no sign change within xi = 7 (n > ~3.05) is a clear error."""
    _, _, ierr, err = core().sc_poly(npoly, 1.0, 1.0, NRGRID)
    assert ierr == 2
    assert "no surface" in msg(err)


@pytest.mark.parametrize(("npoly", "amass", "radius", "nr"), [
    (0.0, 1.0, 1.0, NRGRID), (-1.0, 1.0, 1.0, NRGRID), (np.inf, 1.0, 1.0, NRGRID),
    (1.0, 0.0, 1.0, NRGRID), (1.0, 1.0, -1.0, NRGRID), (1.0, 1.0, 1.0, 2),
])
def test_poly_bad_arguments(npoly: float, amass: float, radius: float, nr: int) -> None:
    """n <= 0 (GAM = 1 gives n = inf), M <= 0, R <= 0 and NR < 3 are rejected."""
    _, _, ierr, err = core().sc_poly(npoly, amass, radius, nr)
    assert ierr == 1
    assert msg(err).startswith("POLY:")


# --------------------------------------------------------------------------- SETUP1ES


# Validation V3 (README)
@pytest.mark.parametrize(("nreq", "count"), [(1000, 531), (10000, 4921), (100000, 48845)])
def test_1es_lattice_counts(nreq: int, count: int) -> None:
    """Appendix B 3 / §9.6 / B16: the lattice keeps ~0.49 of the requested N."""
    assert core().sc_setup1es_count(nreq, 2.0, 1.0, 1.0) == count


def test_1es_count_rejects_bad_input() -> None:
    assert core().sc_setup1es_count(1000, 1.0, 1.0, 1.0) == -1
    assert core().sc_setup1es_count(0, 2.0, 1.0, 1.0) == -1
    assert core().sc_setup1es_count(1000, 2.0, 1.0, 0.0) == -1


def setup_1es(nreq: int = 16000, nnopt: int = 48, gam: float = 2.0, amns: float = 1.0,
              rns: float = 1.0) -> dict[str, np.ndarray]:
    """Run SETUP1ES placement and return the first np entries of each array."""
    npart, x, y, z, am, hp, a, ierr, err = core().sc_setup1es(nreq, nnopt, gam, amns, rns, nreq)
    assert ierr == 0, msg(err)
    return {"x": x[:npart], "y": y[:npart], "z": z[:npart], "am": am[:npart],
            "hp": hp[:npart], "a": a[:npart]}


# Validation V4 (README)
def test_1es_reference_run_summary() -> None:
    """The 1es reference run (N = 16000, NNOPT = 48): log.txt numbers.

    Counts and kmax are exact. The spacing and H are float32 powers in the original
    (observed 1.6e-8 and 6e-8 relative). The original's total mass is a float32 sum
    of 7803 terms (1.00525904 against our float64 1.00525451, 4.5e-6 relative), and
    every renormalised mass inherits that factor, hence 1e-5 on the mass extremes;
    their ratio does not depend on the total (1e-6).
    """
    s, kmax = core().sc_lattice_spacing(16000, 1.0)
    assert kmax == 13
    assert s == pytest.approx(9.10742059e-02, rel=F32_ULP_REL)
    p = setup_1es()
    assert p["x"].size == 7803
    assert np.all(p["hp"] == p["hp"][0])
    assert p["hp"][0] == pytest.approx(0.115451701, rel=1e-6)
    assert p["am"].min() == pytest.approx(2.70064061e-06, rel=1e-5)
    assert p["am"].max() == pytest.approx(4.19413031e-04, rel=1e-5)
    assert p["am"].max() / p["am"].min() == pytest.approx(4.19413031e-04 / 2.70064061e-06, rel=1e-6)
    _, kpoly, _, _ = core().sc_poly(1.0, 1.0, 1.0, NRGRID)
    np.testing.assert_array_equal(p["a"], kpoly)


@pytest.mark.parametrize("setup", ["1es", "1em"])
def test_mass_total_and_centre_of_mass(setup: str) -> None:
    """Masses sum to AMNS and the mass-weighted centre of mass is the origin."""
    amns, rns = 1.7, 0.8
    call = core().sc_setup1es if setup == "1es" else core().sc_setup1em
    npart, x, y, z, am, hp, _, ierr, err = call(3000, 48, 2.0, amns, rns, 3000)
    assert ierr == 0, msg(err)
    am = am[:npart]
    assert am.sum() == pytest.approx(amns, rel=1e-13)
    for c in (x[:npart], y[:npart], z[:npart]):
        assert abs(np.sum(am * c)) < 1e-14 * amns * rns
    assert (np.sqrt(x[:npart] ** 2 + y[:npart] ** 2 + z[:npart] ** 2) < 1.01 * rns).all()
    assert np.isfinite(hp[:npart]).all() and (hp[:npart] > 0).all()


def test_1es_scales_with_radius_and_mass() -> None:
    """s and the jitter scale with RNS, so positions and h scale by RNS and masses by AMNS."""
    p1 = setup_1es(nreq=4000)
    p2 = setup_1es(nreq=4000, amns=3.0, rns=2.0)
    assert p2["x"].size == p1["x"].size
    for c in ("x", "y", "z", "hp"):
        np.testing.assert_allclose(p2[c], 2.0 * p1[c], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(p2["am"], 3.0 * p1["am"], rtol=1e-12)


def test_1es_matches_reference_dump(reference_dir: Path) -> None:
    """Particle by particle against 1es/out000.sph (same order, same lattice).

    Positions: the reconstructed t = 0 positions (see initial_positions). Masses:
    the reference masses are ours times the common float32-total factor (about
    1 - 4.4e-6) to 3e-7, except for the rare particles whose float32 radius falls
    on the other side of a density-table boundary than our float64 one (2 of 7803
    here); those differ by one table step, below 0.5 % of the mass.
    """
    p = setup_1es()
    x0 = initial_positions(reference_dir / "1es" / "out000.sph")
    assert x0.shape[0] == p["x"].size
    ours = np.column_stack([p["x"], p["y"], p["z"]])
    assert np.abs(ours - x0).max() < POSITION_TOL
    _, ref = read_dump(reference_dir / "1es" / "out000.sph")
    ratio = ref[:, 3] / p["am"]
    common = np.median(ratio)
    assert common == pytest.approx(1.0, abs=1e-5)
    off = np.abs(ratio / common - 1) > 3e-7
    assert off.sum() <= 8
    assert (np.abs(ratio[off] / common - 1) < 5e-3).all()


# --------------------------------------------------------------------------- SETUP1EM


# Validation V3 (README)
def test_1em_test_vector() -> None:
    """§9.5 / Appendix B 1: first accepted tries 5, 17, 34 and 164 in 1000 tries.

    The coordinates are -1 + 2 ran1, exact in float64 and equal to the original's
    float32 values; the spec prints 8 digits, so one float32 ulp is allowed.
    """
    naccept, tries, pts, ierr, err = core().sc_1em_first_points(2.0, 1000, 3)
    assert ierr == 0, msg(err)
    assert naccept == 164
    np.testing.assert_array_equal(tries, [5, 17, 34])
    expected = np.array([[0.33995092, 0.37802780, -0.45239711],
                         [-0.37437260, -0.02006507, 0.15232575],
                         [-0.27767110, 0.10418653, -0.53922975]])
    got = pts.T.astype(np.float32).astype(np.float64)
    assert (np.abs(got - expected) <= np.spacing(np.abs(expected).astype(np.float32))).all()


def test_1em_positions_masses_and_radius() -> None:
    """Equal masses AMNS/N; positions scale with RNS (same sequence, COM shift scales too)."""
    n = 2000
    npart, x, y, z, am, _, _, ierr, err = core().sc_setup1em(n, 48, 2.0, 1.0, 1.0, n)
    assert ierr == 0, msg(err)
    assert npart == n
    np.testing.assert_allclose(am, 1.0 / n, rtol=1e-12)
    npart2, x2, y2, z2, am2, _, _, ierr, err = core().sc_setup1em(n, 48, 2.0, 5.0, 2.5, n)
    assert ierr == 0, msg(err)
    assert npart2 == n
    np.testing.assert_allclose(am2, 5.0 / n, rtol=1e-12)
    for c1, c2 in ((x, x2), (y, y2), (z, z2)):
        np.testing.assert_allclose(c2, 2.5 * c1, rtol=1e-12, atol=1e-14)


def test_1em_matches_reference_dump(reference_dir: Path) -> None:
    """Particle by particle against 1em/out000.sph (N = 4000).

    Same accepted points in the same order: reconstructed t = 0 positions within
    POSITION_TOL. The reference masses are AMNS/N over a float32 sum of 4000
    equal masses (0.999973118), i.e. 2.7e-5 above ours, the same for all.
    """
    n = 4000
    npart, x, y, z, am, _, a, ierr, err = core().sc_setup1em(n, 48, 2.0, 1.0, 1.0, n)
    assert ierr == 0, msg(err)
    x0 = initial_positions(reference_dir / "1em" / "out000.sph")
    assert x0.shape == (npart, 3)
    assert np.abs(np.column_stack([x, y, z]) - x0).max() < POSITION_TOL
    _, ref = read_dump(reference_dir / "1em" / "out000.sph")
    np.testing.assert_allclose(ref[:, 3], am, rtol=5e-5)
    np.testing.assert_allclose(ref[:, 12], a, rtol=F32_ULP_REL)


# --------------------------------------------------------------------------- OPTHP2


def opthp2_expected(x: np.ndarray, y: np.ndarray, z: np.ndarray, nnopt: int, gam: float,
                    amns: float, rns: float) -> np.ndarray:
    """§9.3 recomputed in numpy: h = 0.9 C (NNOPT/n_i)^(1/3) RNS, floor at the last rho > 0."""
    rho, _, ierr, err = core().sc_poly(1 / (gam - 1), amns, rns, NRGRID)
    assert ierr == 0, msg(err)
    r = np.sqrt(x**2 + y**2 + z**2)
    idx = np.clip(1 + np.floor(r / rns * (NRGRID - 1)).astype(int), 1, NRGRID) - 1
    rhoi = rho[idx]
    rhoi = np.where(rhoi > 0, rhoi, rho[rho > 0][-1])
    c = (3 / (32 * np.pi)) ** (1 / 3)
    return 0.9 * c * (nnopt / (rhoi * x.size / amns)) ** (1 / 3) * rns


def test_opthp2_guess_formula_and_floor() -> None:
    """§9.3, B15, B17: exponent 1/3, the extra RNS factor, finite h at and beyond the surface."""
    rns, amns = 2.0, 1.5
    x = np.array([0.0, 0.5, 1.0, 1.9, 2.0, 2.6])
    y = np.array([0.0, 0.3, 0.0, 0.2, 0.0, 0.0])
    z = np.zeros_like(x)
    hp, ierr, err = core().sc_opthp2_guess(x, y, z, 48, 2.0, amns, rns)
    assert ierr == 0, msg(err)
    assert np.isfinite(hp).all() and (hp > 0).all()
    np.testing.assert_allclose(hp, opthp2_expected(x, y, z, 48, 2.0, amns, rns), rtol=1e-12)
    assert hp[4] == hp[5]  # r = RNS and r > RNS both use the floor density


def test_1em_hp_is_the_opthp2_guess() -> None:
    """SETUP1EM returns the OPTHP2 initial guess at the COM-shifted positions."""
    n = 3000
    npart, x, y, z, _, hp, _, ierr, err = core().sc_setup1em(n, 40, 5.0 / 3.0, 1.0, 1.0, n)
    assert ierr == 0, msg(err)
    assert npart == n
    np.testing.assert_allclose(hp, opthp2_expected(x, y, z, 40, 5.0 / 3.0, 1.0, 1.0), rtol=1e-12)


# --------------------------------------------------------------------------- errors


@pytest.mark.parametrize("name", ["sc_setup1es", "sc_setup1em"])
@pytest.mark.parametrize(("args", "field"), [
    ((1000, 48, 1.0, 1.0, 1.0), "GAM"),
    ((0, 48, 2.0, 1.0, 1.0), "N"),
    ((1000, 0, 2.0, 1.0, 1.0), "NNOPT"),
    ((1000, 48, 2.0, -1.0, 1.0), "AMNS"),
    ((1000, 48, 2.0, 1.0, 0.0), "RNS"),
    ((1000, 48, 1.2, 1.0, 1.0), "no surface"),
])
def test_setup_bad_input(name: str, args: tuple, field: str) -> None:
    """Bad &INPUT values give ierr != 0 and a one-line message naming the field."""
    npart, *_, ierr, err = getattr(core(), name)(*args, 1000)
    assert ierr != 0 and npart == 0
    text = msg(err)
    assert field in text and "\n" not in text


def test_setup_nmax_too_small() -> None:
    """The original's "Reached nmax": more kept particles than the caller's arrays hold."""
    npart, *_, ierr, err = core().sc_setup1es(16000, 48, 2.0, 1.0, 1.0, 7802)
    assert ierr != 0 and npart == 0 and "Reached nmax" in msg(err)
    npart, *_, ierr, err = core().sc_setup1em(100, 48, 2.0, 1.0, 1.0, 99)
    assert ierr != 0 and npart == 0 and "Reached nmax" in msg(err)
