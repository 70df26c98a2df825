"""Tests of QGRAV, the FFT self-gravity (spec §6, Appendix B item 5), through starcrash._core.

Units: code units with G = 1; masses, lengths and times are dimensionless.
The mesh geometry (spec §6.2): HX = (XGRMAX - XGRMIN)/(NGRAV - 2.2), node a (1-based) at
XMIN + (a-1) HX with XMIN = XGRMIN - 1.1 HX.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import require_program
from starcrash import _core

HERE = Path(__file__).resolve().parent


@pytest.fixture(scope="module")
def fcomm() -> int:
    """MPI_COMM_WORLD of this process (a singleton when pytest is not under mpirun)."""
    comm, _rank, _size = _core.sc_gravity_comm_world()
    return comm


def spacing(box: np.ndarray, ngrav: int) -> np.ndarray:
    """Mesh spacing (HX, HY, HZ) of spec §6.2."""
    return (box[1:6:2] - box[0:6:2]) / (ngrav - 2.2)


def node_positions(box: np.ndarray, ngrav: int, idx: np.ndarray) -> np.ndarray:
    """Positions (n, 3) of the 1-based mesh nodes idx (n, 3)."""
    h = spacing(box, ngrav)
    return box[0:6:2] - 1.1 * h + (idx - 1) * h


def qgrav(fcomm: int, ngrav: int, pos: np.ndarray, am: np.ndarray, ngr: int, box: np.ndarray,
          t: float = 0.0, selfcorr: int = 0):
    """Call sc_qgrav; returns (ngr, box, g (n, 3), grpot, npout)."""
    ngr_out, box_out, gx, gy, gz, grpot, npout = _core.sc_qgrav(
        fcomm, ngrav, pos[:, 0].copy(), pos[:, 1].copy(), pos[:, 2].copy(), am, ngr,
        box.copy(), t, selfcorr)
    return ngr_out, box_out, np.stack([gx, gy, gz], axis=1), grpot, npout


def uniform_cube(n: int, seed: int, half: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """n random positions in [-half, half]^3 and masses in [0.5, 1.5] normalised to 1."""
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-half, half, size=(n, 3))
    am = rng.uniform(0.5, 1.5, size=n)
    return pos, am / am.sum()


# --- (1) spec Appendix B item 5: unit point mass at a node ------------------------------------
# Validation V8 (README)
def test_point_mass_at_node(fcomm: int) -> None:
    """Phi = -1/r at every other node, -4/r_c at its own node; mesh force = its stencil."""
    ngrav = 32
    box = np.array([-1.0, 1.0, -0.8, 1.3, -0.6, 0.6, 0.0, 0.0, 0.0])  # anisotropic cells
    h = spacing(box, ngrav)
    src = np.array([7, 20, 13])
    grid = np.stack(np.meshgrid(*[np.arange(1, ngrav)] * 3, indexing="ij"), -1).reshape(-1, 3)
    probes = grid[np.any(grid != src, axis=1)]
    idx = np.vstack([src, probes])
    pos = node_positions(box, ngrav, idx)
    am = np.zeros(len(idx))
    am[0] = 1.0  # the probes are massless
    _, _, g, grpot, npout = qgrav(fcomm, ngrav, pos, am, 1, box)
    assert npout == 0
    d = (idx[1:] - src) * h
    r = np.linalg.norm(d, axis=1)
    # 1e-6 relative (spec): the FFT gives ~1e-14; the 1e-10 added to r in G (§6.3) ~2.5e-9.
    np.testing.assert_allclose(grpot[1:], -1.0 / r, rtol=1e-6)
    rc = np.sqrt(np.sum(h**2) / 3.0)
    assert grpot[0] == pytest.approx(-4.0 / rc, rel=1e-6)

    # §6.5: F_x(a) = (Phi(a-1) - Phi(a+1))/(2 HX) with the exact node potential; 0 on a = 1.
    def node_phi(dd: np.ndarray) -> np.ndarray:
        rr = np.linalg.norm(dd, axis=1)
        out = np.full(len(rr), -4.0 / rc)
        far = rr > 1e-3 * h.min()
        out[far] = -1.0 / rr[far]
        return out

    for k in range(3):
        e = np.zeros(3)
        e[k] = h[k]
        fex = (node_phi(d - e) - node_phi(d + e)) / (2.0 * h[k])
        fex[idx[1:, k] == 1] = 0.0
        np.testing.assert_allclose(g[1:, k], fex, rtol=0, atol=1e-6 / r.min() ** 2)


# --- (2) random cloud against direct summation ------------------------------------------------
# Validation V9 (README)
def test_random_cloud_vs_direct(fcomm: int) -> None:
    """rms relative force error against Plummer direct summation with eps = one cell."""
    ngrav = 32
    pos, am = uniform_cube(2000, seed=1234)
    box = np.array([-1.2, 1.2, -1.2, 1.2, -1.2, 1.2, 0.0, 0.0, 0.0])
    h = spacing(box, ngrav)[0]
    _, _, g, grpot, npout = qgrav(fcomm, ngrav, pos, am, 1, box, selfcorr=1)
    assert npout == 0
    dgx, dgy, dgz, dpot = _core.sc_direct_gravity(pos[:, 0], pos[:, 1], pos[:, 2], am, h)
    gd = np.stack([dgx, dgy, dgz], axis=1)
    rel = np.linalg.norm(g - gd, axis=1) / np.linalg.norm(gd, axis=1)
    rms = np.sqrt(np.mean(rel**2))
    # Measured 0.101 (median 0.057) for this cloud, NGRAV = 32 (h = 0.0805), eps = h. The
    # error is not FFT round-off: it is the difference between two softenings at the scale
    # h (CIC's anisotropic cloud-cloud force against Plummer's), which dominates for the
    # close pairs of a random cloud (mean spacing 0.16 = 2h). Bound = 1.5 x measured.
    assert rms < 0.15
    # Potentials agree far better (dominated by distant mass): measured 1.2e-2 rms.
    assert np.sqrt(np.mean(((grpot - dpot) / dpot) ** 2)) < 0.02


# --- (3) uniform-density sphere: interior force linear in r -----------------------------------
def test_uniform_sphere_interior_linear(fcomm: int) -> None:
    """g_r = -M r / R^3 inside a uniform sphere (lattice, M = R = 1)."""
    nl = 40
    s0 = 2.0 / nl
    c = -1.0 + (np.arange(nl) + 0.5) * s0
    pos = np.stack(np.meshgrid(c, c, c, indexing="ij"), -1).reshape(-1, 3)
    pos = pos[np.linalg.norm(pos, axis=1) < 1.0]
    am = np.full(len(pos), 1.0 / len(pos))
    box = np.array([-1.5, 1.5, -1.5, 1.5, -1.5, 1.5, 0.0, 0.0, 0.0])
    _, _, g, _, npout = qgrav(fcomm, 32, pos, am, 1, box, selfcorr=1)
    assert npout == 0
    r = np.linalg.norm(pos, axis=1)
    sel = (r > 0.1) & (r < 0.8)
    gr = np.sum(g[sel] * pos[sel], axis=1) / r[sel]
    slope = np.polyfit(r[sel], gr, 1)
    # Measured: max |g_r + r| = 3.2e-3 M/R^2 (rms 9.4e-4) on 33552 lattice particles,
    # NGRAV = 32 (h = 0.10 R); bounds 1.5 x measured. The slope is -M/R^3 to 0.2 %.
    assert np.max(np.abs(gr + r[sel])) < 5e-3
    assert slope[0] == pytest.approx(-1.0, abs=5e-3)
    assert abs(slope[1]) < 2e-3


# --- (4) particles off the grid feel the monopole ---------------------------------------------
def test_off_grid_monopole(fcomm: int) -> None:
    """§6.6: outside particles get -M_in/r and the inside ones get the reaction."""
    pos, am = uniform_cube(500, seed=99)
    box = np.array([-1.2, 1.2, -1.2, 1.2, -1.2, 1.2, 0.0, 0.0, 0.0])
    _, _, g0, pot0, npout0 = qgrav(fcomm, 32, pos, am, 1, box)
    assert npout0 == 0
    far = np.array([[5.0, 0.2, 0.0], [-3.0, 4.0, 1.0], [0.3, -0.1, -6.0]])
    mfar = np.array([0.01, 0.02, 0.005])
    allpos = np.vstack([pos, far])
    allam = np.concatenate([am, mfar])
    _, _, g, pot, npout = qgrav(fcomm, 32, allpos, allam, 1, box)
    assert npout == 3
    m_in = am.sum()
    cm = np.sum(am[:, None] * pos, axis=0) / m_in
    d = far - cm
    r = np.linalg.norm(d, axis=1)
    np.testing.assert_allclose(pot[-3:], -m_in / r, rtol=1e-12)
    np.testing.assert_allclose(g[-3:], -m_in * d / r[:, None] ** 3, rtol=1e-12)
    dpot = -np.sum(mfar / r)
    dg = np.sum(mfar[:, None] * d / r[:, None] ** 3, axis=0)
    np.testing.assert_allclose(pot[:-3] - pot0, dpot, rtol=0, atol=1e-12)
    np.testing.assert_allclose(g[:-3] - g0, np.broadcast_to(dg, g0.shape), rtol=0, atol=1e-12)


# --- (5) NGR = 2 sets the box to the particle extent; the other box modes of §6.1 -------------
def test_ngr2_box_is_particle_extent(fcomm: int) -> None:
    """NGR = 2: box = exact min/max of the particles, nobody off the grid, NGR stays 2."""
    pos, am = uniform_cube(400, seed=5)
    box = np.array([-9.0, 9.0, -9.0, 9.0, -9.0, 9.0, 2.0, 2.0, 2.0])
    ngr, box_out, _, _, npout = qgrav(fcomm, 16, pos, am, 2, box)
    assert ngr == 2
    assert npout == 0
    ext = np.column_stack([pos.min(axis=0), pos.max(axis=0)]).ravel()
    assert np.array_equal(box_out[:6], ext)
    assert np.array_equal(box_out[6:], box[6:])


def test_ngr21_switches_to_fixed_box(fcomm: int) -> None:
    """NGR = 21: extent until T > TGR = 5, then the LIM box and NGR = 1."""
    pos, am = uniform_cube(400, seed=6)
    box = np.array([-9.0, 9.0, -9.0, 9.0, -9.0, 9.0, 2.0, 1.5, 1.8])
    ngr, b1, _, _, _ = qgrav(fcomm, 16, pos, am, 21, box, t=4.0)
    assert ngr == 21
    assert b1[0] == pos[:, 0].min() and b1[5] == pos[:, 2].max()
    ngr, b2, _, _, _ = qgrav(fcomm, 16, pos, am, 21, b1, t=6.0)
    assert ngr == 1
    np.testing.assert_array_equal(b2[:6], [-2.0, 2.0, -1.5, 1.5, -1.8, 1.8])


def test_ngr_mass_cut_modes(fcomm: int) -> None:
    """NGR = 29x -> 9x once the LIM box is crossed; 9x cuts only crossing dimensions (B6:
    also when x did not cross); 398 clamps to +-2 LIM."""
    pos, am = uniform_cube(400, seed=7)
    ext = np.column_stack([pos.min(axis=0), pos.max(axis=0)]).ravel()
    # Nothing crosses LIM = 2: 295 behaves like NGR = 2.
    ngr, b, _, _, _ = qgrav(fcomm, 16, pos, am, 295, np.r_[ext, 2.0, 2.0, 2.0])
    assert ngr == 295 and np.array_equal(b[:6], ext)
    # x crosses 0.5: NGR -> 95, the x sides move in to cut 2.5 % of the mass each.
    ngr, b, _, _, npout = qgrav(fcomm, 16, pos, am, 295, np.r_[ext, 0.5, 2.0, 2.0])
    assert ngr == 95
    assert ext[0] < b[0] < -0.5 and 0.5 < b[1] < ext[1]
    assert np.array_equal(b[2:6], ext[2:6])
    assert 0 < npout < 0.1 * len(pos)
    # Only y crosses: the y cut is finite (the original's AMTOT = 0 gave the extent).
    ngr, b, _, _, _ = qgrav(fcomm, 16, pos, am, 95, np.r_[ext, 2.0, 0.5, 2.0])
    assert ngr == 95
    assert ext[2] < b[2] < -0.5 and 0.5 < b[3] < ext[3]
    assert np.array_equal(b[[0, 1, 4, 5]], ext[[0, 1, 4, 5]])
    # 398: cut 1 % per side, then clamp to +-2 LIM = +-0.6.
    ngr, b, _, _, _ = qgrav(fcomm, 16, pos, am, 398, np.r_[ext, 0.3, 0.3, 0.3])
    assert ngr == 398
    np.testing.assert_array_equal(b[:6], [-0.6, 0.6] * 3)


# --- self-interaction correction ---------------------------------------------------------------
def test_selfcorr_lone_particle_feels_nothing(fcomm: int) -> None:
    """A lone particle anywhere on the mesh, first cells included, has Phi = g = 0 with the
    self-correction; without it, it feels its own cloud (-4 m/r_c-ish and, in a first cell
    where the mesh force is cut, a self force)."""
    ngrav = 16
    box = np.array([-1.0, 1.0, -1.0, 1.0, -1.0, 1.0, 0.0, 0.0, 0.0])
    h = spacing(box, ngrav)
    rng = np.random.default_rng(11)
    lo = box[0:6:2] - 1.1 * h
    worst_on, worst_self_force = 0.0, 0.0
    for k in range(60):
        frac = rng.uniform(0.0, ngrav - 1.0001, size=3)
        frac[k % 3] = rng.uniform(0.0, 1.0)  # one coordinate in the first cell
        p = (lo + frac * h)[None, :]
        _, _, g, pot, npout = qgrav(fcomm, ngrav, p, np.ones(1), 1, box, selfcorr=1)
        assert npout == 0
        worst_on = max(worst_on, abs(pot[0]), np.abs(g).max())
        _, _, g, pot, _ = qgrav(fcomm, ngrav, p, np.ones(1), 1, box, selfcorr=0)
        assert pot[0] < -1.0 / h.max()
        worst_self_force = max(worst_self_force, np.abs(g).max())
    assert worst_on < 1e-10  # measured 9e-15 (round-off of a -4/r_c-sized cancellation)
    assert worst_self_force > 1.0  # measured up to 17.5 (m = 1, h = 0.146): not vacuous


def test_selfcorr_uniform_sphere_energy(fcomm: int) -> None:
    """W = 0.5 sum m Phi for 8000 random particles in a unit sphere (analytic -0.6 M^2/R):
    the self-correction removes the CIC self energy that makes W too negative."""
    rng = np.random.default_rng(1234)
    pts = rng.uniform(-1.0, 1.0, size=(40000, 3))
    pos = pts[np.sum(pts**2, axis=1) < 1.0][:8000]
    am = np.full(8000, 1.0 / 8000)
    box = np.array([-1.5, 1.5, -1.5, 1.5, -1.5, 1.5, 0.0, 0.0, 0.0])
    w_on = 0.5 * np.sum(am * qgrav(fcomm, 64, pos, am, 1, box, selfcorr=1)[3])
    w_off = 0.5 * np.sum(am * qgrav(fcomm, 64, pos, am, 1, box, selfcorr=0)[3])
    pot_d = _core.sc_direct_gravity(pos[:, 0], pos[:, 1], pos[:, 2], am, 0.0)[3]
    w_direct = 0.5 * np.sum(am * pot_d)
    # Measured: on -0.59848, off -0.60081, direct (eps = 0) -0.59874; relative to direct
    # 4.4e-4 and 3.4e-3. Bounds: about 1.5 x measured, and the ordering.
    assert abs(w_on / w_direct - 1.0) < 7e-4
    assert abs(w_off / w_direct - 1.0) > 2e-3
    assert w_off < w_direct
    assert w_on == pytest.approx(-0.6, rel=5e-3)


# --- the pruned FFT against the full zero-padded transform ------------------------------------
def full_fft_reference(pos: np.ndarray, am: np.ndarray, box: np.ndarray, ngrav: int
                       ) -> tuple[np.ndarray, np.ndarray]:
    """QGRAV without self-correction for particles all inside the mesh, straight from spec
    §6.2-6.5 with numpy: CIC masses on the whole NNGRAV^3 mesh, G of §6.3 on the whole mesh,
    Phi = irfftn(rfftn(4 pi M) rfftn(G)) (numpy's inverse includes the 1/NNGRAV^3), then the
    CIC interpolation of Phi and of the central-difference forces (zero on node 1).
    Returns (g (n, 3), grpot). No pruning, no symmetry of G used: the reference for
    gravity_fft's pruned transform."""
    nn = 2 * ngrav
    h = spacing(box, ngrav)
    xi = (pos - (box[0:6:2] - 1.1 * h)) / h + 1.0
    assert np.all((xi >= 1.0) & (xi < ngrav)), "reference: particles must be inside"
    i0 = np.floor(xi).astype(int) - 1  # 0-based node of the cell's lower corner
    f = xi - np.floor(xi)
    w = [np.stack([1.0 - f[:, k], f[:, k]]) for k in range(3)]
    mass = np.zeros((nn, nn, nn))
    for p in range(2):
        for q in range(2):
            for r in range(2):
                np.add.at(mass, (i0[:, 0] + p, i0[:, 1] + q, i0[:, 2] + r),
                          am * w[0][p] * w[1][q] * w[2][r])
    j = np.arange(nn)
    d = np.minimum(j, nn - j)
    dx, dy, dz = np.meshgrid(d * h[0], d * h[1], d * h[2], indexing="ij")
    green = -1.0 / (4.0 * np.pi * (np.sqrt(dx**2 + dy**2 + dz**2) + 1e-10))
    green[0, 0, 0] = -1.0 / (np.pi * np.sqrt(np.sum(h**2) / 3.0))
    phi = np.fft.irfftn(np.fft.rfftn(4.0 * np.pi * mass) * np.fft.rfftn(green),
                        s=mass.shape, axes=(0, 1, 2))
    grpot = np.zeros(len(am))
    g = np.zeros((len(am), 3))
    for p in range(2):
        for q in range(2):
            for r in range(2):
                a = i0 + [p, q, r]
                wt = w[0][p] * w[1][q] * w[2][r]
                grpot += wt * phi[a[:, 0], a[:, 1], a[:, 2]]
                for k in range(3):
                    e = np.zeros(3, dtype=int)
                    e[k] = 1
                    lo, hi = a - e, a + e
                    lo[:, k] = np.maximum(lo[:, k], 0)  # masked below where a = node 1
                    fk = (phi[lo[:, 0], lo[:, 1], lo[:, 2]] - phi[hi[:, 0], hi[:, 1], hi[:, 2]])
                    g[:, k] += np.where(a[:, k] > 0, wt * fk, 0.0) / (2.0 * h[k])
    return g, grpot


def assert_matches_reference(g: np.ndarray, grpot: np.ndarray, gref: np.ndarray,
                             pref: np.ndarray) -> None:
    """Round-off agreement (max abs difference relative to the largest value)."""
    # Measured: g 7e-15 (NGRAV 20, 1 and 2 ranks), 1.4e-14 (33), 2.4e-14 (64); Phi 6e-16 to
    # 8e-16. Tried: keeping z <= NGRAV instead of NGRAV+1 after the backward z transform, or
    # mirroring the Green's spectrum by k -> NNGRAV+1-k, fails every case of both tests.
    assert np.max(np.abs(g - gref)) <= 1e-12 * np.max(np.abs(gref))
    assert np.max(np.abs(grpot - pref)) <= 1e-12 * np.max(np.abs(pref))


@pytest.mark.parametrize("ngrav", [20, 33])
def test_pruned_fft_matches_full_fft(fcomm: int, ngrav: int) -> None:
    """gravity_fft transforms only the non-zero corner of the zero-padded mesh and keeps only
    the nodes 1..NGRAV+1 it reads (and gets the Green's spectrum from a DCT of one octant):
    the result must be the full transform's to round-off. Particles fill every cell, first
    and last included, of an anisotropic mesh; NGRAV = 33 has an odd NGRAV and an FFT
    length 66 = 2 3 11."""
    from mpi_gravity_check import pruning_particles

    box = np.array([-1.0, 1.0, -0.7, 1.1, -0.5, 0.4, 0.0, 0.0, 0.0])
    pos, am = pruning_particles(ngrav, box, 3000, seed=ngrav)
    hit = np.floor((pos - (box[0:6:2] - 1.1 * spacing(box, ngrav))) / spacing(box, ngrav))
    assert hit.min() == 0 and hit.max() == ngrav - 2  # both edge cells, every dimension
    _, _, g, grpot, npout = qgrav(fcomm, ngrav, pos, am, 1, box)
    assert npout == 0
    assert_matches_reference(g, grpot, *full_fft_reference(pos, am, box, ngrav))


# --- decomposition independence (spec §11 B3) ----------------------------------------------------
def _mpirun_check(nranks: int, outfile: Path) -> None:
    """Run tests/mpi_gravity_check.py on nranks ranks, writing outfile."""
    env = dict(os.environ)
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
    cmd = ["mpirun", "--oversubscribe", "-n", str(nranks), sys.executable,
           str(HERE / "mpi_gravity_check.py"), str(outfile)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"{' '.join(cmd)} failed:\n{proc.stdout}\n{proc.stderr}"


def test_one_vs_two_ranks(tmp_path: Path) -> None:
    """1 and 2 ranks agree to round-off, both ranks of the 2-rank run hold the same data, and
    the 2-rank pruned FFT matches the full transform."""
    require_program("mpirun")
    one = tmp_path / "one.npz"
    two = tmp_path / "two.npz"
    _mpirun_check(1, one)
    _mpirun_check(2, two)
    a = np.load(one)
    b = np.load(two)
    b1 = np.load(tmp_path / "two.rank1.npz")
    assert int(a["nranks"]) == 1 and int(b["nranks"]) == 2
    for key in a.files:
        if key == "nranks":
            continue
        assert np.array_equal(b[key], b1[key]), f"ranks differ in {key}"
        scale = max(np.max(np.abs(a[key])), 1e-300)
        # Measured: bitwise identical (deposits are rank-independent by construction; the
        # FFTW_ESTIMATE plans happen to round alike). Round-off is all that is allowed.
        assert np.max(np.abs(a[key] - b[key])) <= 1e-12 * scale, key
    assert int(a["ngr1_npout"]) >= 2  # the two far particles, and a few of the cloud's tail
    assert int(a["ngr2_npout"]) == 0
    # The pruned FFT on 2 ranks (z-slabs 11 + 10, MPI_Alltoallw exchanges) against the full one.
    from mpi_gravity_check import BOX_PRUNE, NGRAV_PRUNE, pruning_particles

    pos, am = pruning_particles(NGRAV_PRUNE, BOX_PRUNE, 1500, seed=4242)
    gref, pref = full_fft_reference(pos, am, BOX_PRUNE, NGRAV_PRUNE)
    assert int(b["ng20_npout"]) == 0
    assert_matches_reference(np.stack([b[f"ng20_g{c}"] for c in "xyz"], axis=1),
                             b["ng20_grpot"], gref, pref)
