"""Bound and unbound mass, the merger remnant (starcrash.analysis) and `starcrash remnant`:
synthetic particle sets whose membership, spin and rotation are known exactly."""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path

import numpy as np
import pytest

from corehelp import run_cli
from starcrash import analysis, plot
from starcrash import io as scio

# Sums of a few thousand float64 masses: bound + unbound agrees with the total to a few ulp of
# the total; 1e-13 relative leaves room for the summation order and still catches a lost or
# double-counted particle (>= 1e-4 of the mass here).
ROUNDOFF = 1e-13


def _plummer(n: int, rng: np.random.Generator, centre=(0.0, 0.0, 0.0), mass: float = 1.0,
             a: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions of a Plummer sphere (cut at 99% of its mass), equal masses, and its exact
    potential -M/sqrt(r^2 + a^2) (G = 1) at each particle."""
    q = rng.uniform(0.0, 0.99, n)
    r = a / np.sqrt(q ** (-2.0 / 3.0) - 1.0)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    pos = np.asarray(centre) + r[:, None] * d
    return pos, np.full(n, mass / n), -mass / np.sqrt(r**2 + a * a)


def _random_dirs(n: int, rng: np.random.Generator) -> np.ndarray:
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1)[:, None]


# ---------------------------------------------------------------------------------------------
# bound_mass_split on arrays
# ---------------------------------------------------------------------------------------------


# Validation V101 (README)
def test_plummer_with_escapers() -> None:
    """A Plummer cluster with u = 0.2|phi| and speeds below 0.8 of the escape speed of
    0.5 v^2 + phi + u = 0 stays bound; 30 particles above 1.3 times it and 5 at rest but hotter
    than their potential (u = 1.5|phi|) are unbound. The 20% margins on both sides are far above
    the shift of the centre-of-mass velocity (< 0.02 of the escape speed), so membership is
    exact."""
    rng = np.random.default_rng(1)
    n = 2000
    pos, m, phi = _plummer(n, rng)
    u = 0.2 * np.abs(phi)
    vesc = np.sqrt(2.0 * (-phi - u))
    frac = rng.uniform(0.0, 0.8, n)
    fast = rng.choice(n, 30, replace=False)
    frac[fast] = rng.uniform(1.3, 2.0, fast.size)
    hot = rng.choice(np.setdiff1d(np.arange(n), fast), 5, replace=False)
    frac[hot] = 0.0
    u[hot] = 1.5 * np.abs(phi[hot])
    vel = (frac * vesc)[:, None] * _random_dirs(n, rng)
    s = analysis.bound_mass_split(pos, vel, m, phi, u)
    expect = np.ones(n, dtype=bool)
    expect[fast] = expect[hot] = False
    assert s.converged
    assert np.array_equal(s.bound, expect)
    assert s.bound_mass == pytest.approx(m[expect].sum(), rel=ROUNDOFF)
    assert s.unbound_mass == pytest.approx(35 * m[0], rel=ROUNDOFF)
    assert abs(s.bound_mass + s.unbound_mass - m.sum()) <= ROUNDOFF * m.sum()
    assert s.remnant_mass == s.bound_mass            # no point masses
    # the remnant's centre of mass is that of the bound particles (1e-12: round-off)
    np.testing.assert_allclose(s.com, analysis.centre_of_mass(pos[expect], m[expect]),
                               rtol=0, atol=1e-12)
    # R90 by its definition: the sphere about the remnant centre of radius R90 holds at least
    # 90% of the bound mass, anything smaller less (exact: a step of the cumulative mass)
    r = np.linalg.norm(pos[expect] - s.com, axis=1)
    assert m[expect][r <= s.r90].sum() >= 0.9 * s.bound_mass
    assert m[expect][r < s.r90].sum() < 0.9 * s.bound_mass


def test_all_unbound() -> None:
    """Every particle hotter than its potential: nothing bound, no remnant (NaN centre)."""
    rng = np.random.default_rng(2)
    pos, m, phi = _plummer(200, rng)
    s = analysis.bound_mass_split(pos, np.zeros((200, 3)), m, phi, 2.0 * np.abs(phi))
    assert not s.bound.any() and s.bound_mass == 0.0 and s.remnant_mass == 0.0
    assert s.unbound_mass == pytest.approx(m.sum(), rel=ROUNDOFF)
    assert np.all(np.isnan(s.com)) and math.isnan(s.r90)


def _symmetric_ball(n: int, rng: np.random.Generator, centre: np.ndarray,
                    axis: np.ndarray) -> np.ndarray:
    """8n points uniform in the unit ball about ``centre``: each random point with its mirror
    image and both turned by 90, 180 and 270 degrees about ``axis``. The centre of mass is then
    ``centre`` and ``axis`` a principal axis of the inertia tensor, to round-off."""
    rel = _random_dirs(n, rng) * rng.uniform(0.0, 1.0, n)[:, None] ** (1.0 / 3.0)
    copies = [np.concatenate([rel, -rel])]
    for _ in range(3):
        last = copies[-1]
        along = (last @ axis)[:, None] * axis
        copies.append(along + np.cross(axis, last))   # a quarter turn about the axis
    return centre + np.concatenate(copies)


# Validation V101 (README)
def test_rotation_profile_and_spin() -> None:
    """A moving sphere rotating about the tilted axis n = (1, 2, 2)/3: Omega1 = 0.3 inside the
    cylinder R_perp < 0.5, Omega2 = 0.1 outside. The mirrored sample makes the frame of the
    centre of mass exact and the axis a principal axis (J parallel to n), so Omega in every
    cylindrical shell (edges at multiples of 0.1) and
    J = sum m Omega R_perp^2 n hold to round-off (1e-12); J also matches the analytic uniform
    ball to the sampling scatter of sum m Omega R_perp^2 (0.9% for 5000 independent points, their
    7 images share R_perp; 4% allowed)."""
    rng = np.random.default_rng(3)
    c0 = np.array([3.0, -2.0, 1.0])
    vc = np.array([0.5, 0.2, -0.1])
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    pos = _symmetric_ball(5000, rng, c0, axis)
    n = pos.shape[0]
    m = np.full(n, 1.0 / n)
    rel = pos - c0
    rperp = np.linalg.norm(rel - (rel @ axis)[:, None] * axis, axis=1)
    omega = np.where(rperp < 0.5, 0.3, 0.1)
    vel = vc + omega[:, None] * np.cross(axis, rel)
    phi = np.full(n, -10.0)          # deep enough for everything to be bound
    s = analysis.bound_mass_split(pos, vel, m, phi, np.zeros(n), nbins=10, rmax=1.0)
    assert s.bound.all() and s.converged and s.iterations == 1
    np.testing.assert_allclose(s.com, c0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(s.vcom, vc, rtol=0, atol=1e-12)
    np.testing.assert_allclose(s.rotation.axis, axis, rtol=0, atol=1e-12)
    np.testing.assert_allclose(s.rotation.edges, np.linspace(0, 1, 11), rtol=0, atol=1e-15)
    want = np.where(s.rotation.r < 0.5, 0.3, 0.1)
    np.testing.assert_allclose(s.rotation.omega, want, rtol=1e-12)
    assert s.rotation.mass.sum() == pytest.approx(1.0, rel=ROUNDOFF)
    j_exact = float(np.sum(m * omega * rperp**2)) * axis
    np.testing.assert_allclose(s.spin, j_exact, rtol=0, atol=1e-12 * np.abs(j_exact).max())
    # uniform ball of radius 1 and mass 1: the moment of inertia about the axis of the part
    # R_perp < s is 3 int_0^s x^3 sqrt(1 - x^2) dx = 2/5 - W^(3/2) + 3/5 W^(5/2), W = 1 - s^2
    # (2/5 for the whole ball)
    w = 1.0 - 0.5**2
    i_in = 0.4 - w**1.5 + 0.6 * w**2.5
    j_analytic = 0.3 * i_in + 0.1 * (0.4 - i_in)
    assert s.spin_magnitude == pytest.approx(j_analytic, rel=0.04)
    # R90 of a uniform ball is 0.9^(1/3); the quantile's sampling error for 5000 independent
    # radii is ~1.5e-3 (1% allowed)
    assert s.r90 == pytest.approx(0.9 ** (1.0 / 3.0), rel=0.01)


# Validation V101 (README)
def test_moving_remnant_frame_iteration() -> None:
    """A Plummer remnant moving at (3, 0, 0) with ejecta (0.3 of its mass, far away, moving at
    -3) and one particle at rest in the lab inside the remnant. In the lab frame every remnant
    particle has positive energy and the resting one negative; only in the remnant's frame is
    the membership right: this needs the iteration (the first centre-of-mass velocity, with
    the ejecta, is 1.6)."""
    rng = np.random.default_rng(4)
    n = 2000
    r0 = np.array([10.0, 5.0, 0.0])
    vrem = np.array([3.0, 0.0, 0.0])
    pos, m, phi = _plummer(n, rng, centre=r0)
    vesc = np.sqrt(-2.0 * phi)
    vel = vrem + (rng.uniform(0.0, 0.6, n) * vesc)[:, None] * _random_dirs(n, rng)
    ne = 1000
    pos_e = r0 + np.array([40.0, 0.0, 0.0]) + 0.5 * _random_dirs(ne, rng)
    vel_e = np.array([-3.0, 0.0, 0.0]) + 0.05 * _random_dirs(ne, rng)
    m_e = np.full(ne, 0.3 / ne)
    phi_e = -1.0 / np.sqrt(((pos_e - r0) ** 2).sum(axis=1) + 1.0)
    pos_rest = r0 + np.array([[0.05, 0.0, 0.0]])
    phi_rest = -1.0 / np.sqrt(0.05**2 + 1.0)
    allpos = np.concatenate([pos, pos_e, pos_rest])
    allvel = np.concatenate([vel, vel_e, np.zeros((1, 3))])
    allm = np.concatenate([m, m_e, [m[0]]])
    allphi = np.concatenate([phi, phi_e, [phi_rest]])
    u = np.zeros(allm.size)
    lab = 0.5 * (allvel**2).sum(axis=1) + allphi
    assert np.all(lab[:n] > 0) and lab[-1] < 0       # the lab frame gets it all wrong
    s = analysis.bound_mass_split(allpos, allvel, allm, allphi, u)
    expect = np.zeros(allm.size, dtype=bool)
    expect[:n] = True
    assert s.converged and s.iterations >= 3
    assert np.array_equal(s.bound, expect)
    assert s.bound_mass == pytest.approx(m.sum(), rel=ROUNDOFF)
    assert abs(s.bound_mass + s.unbound_mass - allm.sum()) <= ROUNDOFF * allm.sum()
    np.testing.assert_allclose(s.vcom, (vel * m[:, None]).sum(axis=0) / m.sum(), rtol=0,
                               atol=1e-12)
    # one pass is not enough: reported as not converged
    s1 = analysis.bound_mass_split(allpos, allvel, allm, allphi, u, max_iter=1)
    assert not s1.converged and s1.iterations == 1
    assert not np.array_equal(s1.bound, expect)


def test_point_masses() -> None:
    """A core point mass at rest at the cluster centre is bound and counts in the remnant (mass,
    centre of mass); a fast one is unbound. Bound + unbound gas = gas mass; remnant = bound gas
    + bound point mass."""
    rng = np.random.default_rng(5)
    n = 1000
    pos, m, phi = _plummer(n, rng)
    vel = (rng.uniform(0.0, 0.5, n) * np.sqrt(-2 * phi))[:, None] * _random_dirs(n, rng)
    pt = np.array([[0.5, 0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.05],
                   [0.1, 2.0, 0.0, 0.0, 5.0, 0.0, 0.0, 0.05]])
    pphi = -1.0 / np.sqrt((pt[:, 1:4] ** 2).sum(axis=1) + 1.0)
    s = analysis.bound_mass_split(pos, vel, m, phi, np.zeros(n), ptmass=pt, ptmass_phi=pphi)
    assert s.converged and s.bound.all()
    assert s.ptmass_bound.tolist() == [True, False]
    assert s.ptmass_bound_mass == 0.5 and s.ptmass_unbound_mass == 0.1
    assert abs(s.bound_mass + s.unbound_mass - s.gas_mass) <= ROUNDOFF * s.gas_mass
    assert s.remnant_mass == pytest.approx(s.bound_mass + 0.5, rel=ROUNDOFF)
    com = ((pos * m[:, None]).sum(axis=0) + 0.5 * pt[0, 1:4]) / (m.sum() + 0.5)
    np.testing.assert_allclose(s.com, com, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="ptmass_phi"):
        analysis.bound_mass_split(pos, vel, m, phi, np.zeros(n), ptmass=pt)
    with pytest.raises(ValueError, match="shape"):
        analysis.bound_mass_split(pos, vel, m, phi, np.zeros(n), ptmass=pt[:, :7],
                                  ptmass_phi=pphi)


def test_ptmass_potential() -> None:
    """Point mass 1 (softening 0.1) at the centre of a mirrored shell of radius 2 and mass 0.6,
    point mass 2 (0.2) at distance 3: phi_1 = -0.6/sqrt(4 + 0.01) - 0.2/sqrt(9 + 0.01) exactly
    (every shell particle at distance 2), to round-off (1e-14)."""
    rng = np.random.default_rng(6)
    d = _random_dirs(250, rng)
    pos = 2.0 * np.concatenate([d, -d])
    m = np.full(500, 0.6 / 500)
    pt = np.array([[1.0, 0, 0, 0, 0, 0, 0, 0.1], [0.2, 0, 3.0, 0, 0, 0, 0, 0.0]])
    phi = analysis.ptmass_potential(pt, pos, m)
    assert phi[0] == pytest.approx(-0.6 / math.sqrt(4.01) - 0.2 / math.sqrt(9.01), rel=1e-14)
    # point mass 2 (no softening) feels point mass 1 at distance 3
    d2 = np.sqrt(((pos - pt[1, 1:4]) ** 2).sum(axis=1))
    assert phi[1] == pytest.approx(-float(np.sum(m / d2)) - 1.0 / 3.0, rel=1e-14)


# ---------------------------------------------------------------------------------------------
# dumps
# ---------------------------------------------------------------------------------------------


def _dump(pos: np.ndarray, vel: np.ndarray, m: np.ndarray, phi: np.ndarray, u: np.ndarray,
          t: float = 0.0, gam: float = 5.0 / 3.0, uvel: np.ndarray | None = None) -> scio.Dump:
    """A dump holding the set, with A = u (GAM - 1)/rho^(GAM - 1) (NINTVAR = 1)."""
    n = m.size
    rho = np.linspace(0.5, 2.0, n)
    zero = np.zeros(n)
    uv = np.zeros((n, 3)) if uvel is None else uvel
    return scio.Dump(n=n, nleft=n, nnopt=48, gam=gam, t=t, x=pos[:, 0], y=pos[:, 1],
                     z=pos[:, 2], am=m, hp=np.full(n, 0.1), rho=rho, vx=vel[:, 0],
                     vy=vel[:, 1], vz=vel[:, 2], vxdot=zero, vydot=zero, vzdot=zero,
                     a=u * (gam - 1.0) / rho ** (gam - 1.0), adot=zero, gx=zero, gy=zero,
                     gz=zero, grpot=phi, ux=uv[:, 0], uy=uv[:, 1], uz=uv[:, 2], realsize=8)


def test_specific_internal_energy() -> None:
    """NINTVAR 1: u = P/((GAM - 1) rho) with P = A rho^GAM (1e-14: round-off); NINTVAR 2: a
    itself; GAM = 1 and unknown NINTVAR refused."""
    n = 5
    d = _dump(np.zeros((n, 3)), np.zeros((n, 3)), np.ones(n), -np.ones(n),
              np.linspace(0.1, 0.5, n))
    pres = d.a * d.rho**d.gam
    np.testing.assert_allclose(analysis.specific_internal_energy(d),
                               pres / ((d.gam - 1.0) * d.rho), rtol=1e-14)
    np.testing.assert_allclose(analysis.specific_internal_energy(d), np.linspace(0.1, 0.5, n),
                               rtol=1e-14)
    d.nintvar = 2
    assert np.array_equal(analysis.specific_internal_energy(d), d.a)
    d.nintvar = 3
    with pytest.raises(ValueError, match="NINTVAR=3"):
        analysis.specific_internal_energy(d)
    d.nintvar = 1
    d.gam = 1.0
    with pytest.raises(ValueError, match="GAM = 1"):
        analysis.specific_internal_energy(d)


def test_dump_velocities_and_ptmass() -> None:
    """A particle with a large leapfrog v but a small coordinate u is bound when u is stored,
    unbound when u is all zero (v used). A dump's point mass gets an estimated potential."""
    rng = np.random.default_rng(7)
    n = 300
    pos, m, phi = _plummer(n, rng)
    vel = np.zeros((n, 3))
    vel[0] = [10.0, 0.0, 0.0]
    uvel = np.zeros((n, 3))
    uvel[0] = [0.01, 0.0, 0.0]
    d = _dump(pos, vel, m, phi, np.zeros(n), uvel=uvel)
    assert analysis.remnant_state(d).bound[0]
    d0 = _dump(pos, vel, m, phi, np.zeros(n))
    assert not analysis.remnant_state(d0).bound[0]
    d0.ptmass = np.array([[0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.1]])
    s = analysis.remnant_state(d0)
    assert s.ptmass_bound.tolist() == [True]
    assert s.remnant_mass == pytest.approx(s.bound_mass + 0.2, rel=ROUNDOFF)


# the number of escapers in each dump of the run folder
_ESCAPERS = (0, 20, 60)


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory) -> Path:
    """out000..out002.sph: a Plummer cluster (u = 0.1|phi|, speeds < 0.7 escape) of which 0,
    20 and 60 particles move at twice the escape speed."""
    d = tmp_path_factory.mktemp("remnant_run")
    rng = np.random.default_rng(8)
    n = 600
    pos, m, phi = _plummer(n, rng)
    u = 0.1 * np.abs(phi)
    vesc = np.sqrt(2.0 * (-phi - u))
    dirs = _random_dirs(n, rng)
    frac0 = rng.uniform(0.0, 0.7, n)
    for k, nesc in enumerate(_ESCAPERS):
        frac = frac0.copy()
        frac[:nesc] = 2.0
        vel = (frac * vesc)[:, None] * dirs
        scio.write_dump(d / f"out{k:03d}.sph", _dump(pos, vel, m, phi, u, t=0.5 * k))
    (d / "notes.txt").write_text("not a dump\n")
    return d


def test_remnant_history(run_folder: Path) -> None:
    """The history of the folder: times, and bound/unbound masses of the known membership to
    round-off (8-byte dumps, so the stored values are the float64 ones)."""
    h = analysis.remnant_history(run_folder)
    assert [Path(f).name for f in h.files] == ["out000.sph", "out001.sph", "out002.sph"]
    np.testing.assert_array_equal(h.t, [0.0, 0.5, 1.0])
    mp = 1.0 / 600
    np.testing.assert_allclose(h.unbound_mass, [k * mp for k in _ESCAPERS], rtol=ROUNDOFF,
                               atol=ROUNDOFF)
    np.testing.assert_allclose(h.bound_mass, [(600 - k) * mp for k in _ESCAPERS],
                               rtol=ROUNDOFF)
    np.testing.assert_allclose(h.bound_mass + h.unbound_mass, 1.0, rtol=ROUNDOFF)
    np.testing.assert_array_equal(h.remnant_mass, h.bound_mass)
    assert h.converged.all() and np.all(np.isfinite(h.r90)) and np.all(h.spin >= 0)


def _table_rows(stdout: str) -> dict[str, list[float]]:
    rows = {}
    for line in stdout.splitlines():
        f = line.split()
        if f and f[0].startswith("out") and f[0].endswith(".sph"):
            rows[f[0]] = [float(x) for x in f[1:7]]
    return rows


# Validation V101 (README)
def test_cli_table_json_plot(run_folder: Path, tmp_path: Path) -> None:
    """`starcrash remnant DIR` prints one row per dump (the values to its 7 printed digits,
    hence 1e-6 relative) and writes nothing; --json gives the history exactly; --plot writes
    a PNG of the fixed size."""
    before = sorted(p.name for p in run_folder.iterdir())
    proc = run_cli(["remnant", str(run_folder)])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    h = analysis.remnant_history(run_folder)
    rows = _table_rows(proc.stdout)
    assert sorted(rows) == ["out000.sph", "out001.sph", "out002.sph"]
    for i, f in enumerate(h.files):
        t, mb, mu, mr, r90, j = rows[Path(f).name]
        assert t == pytest.approx(h.t[i], rel=1e-6, abs=1e-12)
        assert mb == pytest.approx(h.bound_mass[i], rel=1e-6)
        assert mu == pytest.approx(h.unbound_mass[i], rel=1e-6, abs=1e-12)
        assert mr == pytest.approx(h.remnant_mass[i], rel=1e-6)
        assert r90 == pytest.approx(h.r90[i], rel=1e-4)    # printed to 5 digits
        assert j == pytest.approx(h.spin[i], rel=1e-4, abs=1e-12)
    assert sorted(p.name for p in run_folder.iterdir()) == before

    proc = run_cli(["remnant", str(run_folder), "--json"])
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout) == h.as_dict()

    out = tmp_path / "sub" / "remnant.png"
    proc = run_cli(["remnant", str(run_folder), "--plot", str(out)])
    assert proc.returncode == 0, proc.stderr
    assert f"wrote {out}" in proc.stdout
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert struct.unpack(">II", data[16:24]) == plot.FIGURE_PIXELS["remnant"]
    assert sorted(p.name for p in run_folder.iterdir()) == before


# Validation V101 (README)
@pytest.mark.parametrize("kind", ["missing", "empty"])
def test_cli_bad_folder(tmp_path: Path, kind: str) -> None:
    """A missing folder or one without outNNN.sph: exit 2, one error line naming it."""
    d = tmp_path / "nowhere"
    if kind == "empty":
        d.mkdir()
        (d / "out1.txt").write_text("x")
    proc = run_cli(["remnant", str(d)])
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("starcrash: error:")]
    assert len(lines) == 1, proc.stderr
    assert str(d) in lines[0]
    assert ("not a directory" if kind == "missing" else "no outNNN.sph") in lines[0]
    assert proc.stdout == ""
    with pytest.raises(plot.PlotError, match="nowhere"):
        plot.plot_remnant(d, tmp_path / "x.png")
