"""Neighbour lists (NENE vs brute force), ADJUST and momentum conservation of the hydro forces."""

import numpy as np

from corehelp import comm_handle, core, load_particles, set_input


def _cloud(n=3000, seed=1):
    rng = np.random.default_rng(seed)
    x, y, z = rng.normal(size=(3, n)) * 0.5
    h = 0.08 + 0.1 * rng.random(n)
    m = rng.uniform(0.5, 1.5, n) / n
    a = rng.uniform(0.5, 1.0, n)
    return x, y, z, m, h, a


# Validation V5 (README)
def test_neighbour_lists_equal_brute_force():
    set_input(nnopt=48, nnmax=400)
    x, y, z, m, h, a = _cloud()
    load_particles(x, y, z, m, h, a)
    nn, lists = core().sc_nene(len(x), 400)
    pos = np.stack([x, y, z], axis=1)
    assert nn.max() < 400, "cap must not bite in this test"
    for i in range(len(x)):
        r2 = np.sum((pos - pos[i]) ** 2, axis=1)
        expect = set(np.nonzero(r2 < 4 * h[i] ** 2)[0] + 1)  # 1-based, includes i itself
        got = set(lists[: nn[i], i].tolist())
        assert got == expect, f"particle {i + 1}"
        assert (i + 1) in got


def test_neighbour_cap_nnmax():
    """NNMAX never drops neighbours: longer lists grow (NNMAX is only a memory guard, 10*NNMAX)."""
    set_input(nnopt=10, nnmax=20)
    x, y, z, m, h, a = _cloud(n=500)
    h = 1.5 * h
    load_particles(x, y, z, m, h, a)
    nn, lists = core().sc_nene(len(x), 200)
    pos = np.stack([x, y, z], axis=1)
    r2 = np.sum((pos[:, None, :] - pos[None, :, :]) ** 2, axis=2)
    expect = np.sum(r2 < 4 * h[:, None] ** 2, axis=1)
    assert 20 < nn.max() <= 200  # the cap is exceeded, the guard is not
    np.testing.assert_array_equal(nn, expect)
    for i in np.nonzero(nn > 20)[0][:50]:
        assert set(lists[: nn[i], i].tolist()) == set(np.nonzero(r2[i] < 4 * h[i] ** 2)[0] + 1)


def test_adjust_moves_towards_nnopt():
    set_input(nnopt=40, nnmax=400, hmin=-1.0, hmax=-1.0)
    x, y, z, m, h, a = _cloud()
    load_particles(x, y, z, m, h, a)
    nn, _ = core().sc_nene(len(x), 400)
    hnew = core().sc_adjust(len(x))
    expect = h * 0.5 * (1 + (40.0 / nn) ** (1 / 3))
    np.testing.assert_allclose(hnew, expect, rtol=1e-14)


def test_density_matches_direct_sum():
    set_input(nnopt=48, nnmax=400)
    x, y, z, m, h, a = _cloud(n=800)
    load_particles(x, y, z, m, h, a)
    core().sc_nene(len(x), 400)
    rho, por2 = core().sc_rhos(len(x))
    pos = np.stack([x, y, z], axis=1)
    r = np.sqrt(np.sum((pos[:, None, :] - pos[None, :, :]) ** 2, axis=2))
    wi, _ = core().sc_kernel((r / h[:, None]).ravel())
    wj, _ = core().sc_kernel((r / h[None, :]).ravel())
    wi = wi.reshape(r.shape) / h[:, None] ** 3
    wj = wj.reshape(r.shape) / h[None, :] ** 3
    expect = np.sum(m[None, :] * 0.5 * (wi + wj), axis=1)
    np.testing.assert_allclose(rho, expect, rtol=1e-12)
    np.testing.assert_allclose(por2, a * rho ** (2.0 - 2.0), rtol=1e-12)


# Validation V10 (README)
def test_hydro_forces_conserve_momentum():
    set_input(nnopt=48, nnmax=400, gam=5.0 / 3.0)
    x, y, z, m, h, a = _cloud()
    load_particles(x, y, z, m, h, a)
    n = len(x)
    core().sc_nene(n, 400)
    core().sc_rhos(n)
    ax, ay, az = core().sc_hydro(n)
    scale = np.sum(m * np.sqrt(ax**2 + ay**2 + az**2))
    p = np.array([np.sum(m * ax), np.sum(m * ay), np.sum(m * az)])
    assert scale > 0
    # pairwise antisymmetric terms: the sum vanishes to round-off (~1e-16 per term)
    assert np.all(np.abs(p) < 1e-13 * scale)
    # and angular momentum too: each pair force is along r_ij
    tq = np.array([np.sum(m * (y * az - z * ay)), np.sum(m * (z * ax - x * az)),
                   np.sum(m * (x * ay - y * ax))])
    assert np.all(np.abs(tq) < 1e-13 * scale)


def _build_with_skin(n: int) -> None:
    """NENE twice: the first lists of a run are built without a skin (module neighbours), the
    second build has one, whatever ran before in this process (the test order does not matter)."""
    core().sc_nene(n, 400)
    core().sc_nene(n, 400)


# Validation V6 (README)
def test_reused_lists_equal_brute_force_after_small_and_large_moves():
    """Verlet-skin lists (module neighbours): after moves within the skin NENE reuses its
    superset and the lists are still exact; a large move makes it build afresh."""
    set_input(nnopt=48, nnmax=400)
    x, y, z, m, h, a = _cloud()
    load_particles(x, y, z, m, h, a)
    _build_with_skin(len(x))
    rng = np.random.default_rng(5)
    for step, scale in enumerate([0.001, 0.001, 0.05]):
        x, y, z = (c + rng.normal(size=len(c)) * scale for c in (x, y, z))
        # load_particles resets the lists: move the particles inside the core instead
        core().sc_set_positions(x, y, z)
        built0, reused0 = core().sc_nene_counts()
        nn, lists = core().sc_nene(len(x), 400)
        built1, reused1 = core().sc_nene_counts()
        if scale < 0.01:
            assert (built1, reused1) == (built0, reused0 + 1), "a small move reuses the lists"
        else:
            assert (built1, reused1) == (built0 + 1, reused0), "a large move rebuilds them"
        pos = np.stack([x, y, z], axis=1)
        for i in range(len(x)):   # every particle: the README says "identical"
            r2 = np.sum((pos - pos[i]) ** 2, axis=1)
            expect = np.nonzero(r2 < 4 * h[i] ** 2)[0] + 1
            # exact sets, in increasing index (the order the pair loops sum in)
            np.testing.assert_array_equal(lists[: nn[i], i], expect,
                                          err_msg=f"step {step}, particle {i + 1}")


# Validation V6 (README)
def test_fast_particles_make_their_neighbours_search_afresh():
    """A few particles moved far (the rest barely): NENE keeps the supersets, looks the fast
    ones up, searches the owners they reach afresh, and the lists stay exact."""
    set_input(nnopt=48, nnmax=400)
    x, y, z, m, h, a = _cloud()
    load_particles(x, y, z, m, h, a)
    _build_with_skin(len(x))
    rng = np.random.default_rng(11)
    fast = rng.choice(len(x), size=20, replace=False)
    x, y, z = x.copy(), y.copy(), z.copy()
    x[fast] += 0.3 * h[fast]          # far beyond the skin (0.1 of 2h)
    y[fast] -= 0.2 * h[fast]
    core().sc_set_positions(x, y, z)
    built0, reused0 = core().sc_nene_counts()
    searched0 = core().sc_nene_volatile()
    nn, lists = core().sc_nene(len(x), 400)
    built1, reused1 = core().sc_nene_counts()
    assert (built1, reused1) == (built0, reused0 + 1), "the supersets are kept"
    assert core().sc_nene_volatile() > searched0, "some owners were searched afresh"
    pos = np.stack([x, y, z], axis=1)
    for i in range(len(x)):
        r2 = np.sum((pos - pos[i]) ** 2, axis=1)
        expect = np.nonzero(r2 < 4 * h[i] ** 2)[0] + 1
        np.testing.assert_array_equal(lists[: nn[i], i], expect, err_msg=f"particle {i + 1}")


# Validation V7 (README)
def test_reusing_lists_changes_no_bit(tmp_path, monkeypatch):
    """30 iterations of a relaxing 1es star with Verlet-skin reuse (some owners searched
    afresh around fast particles) and with lists built afresh at every NENE give
    bit-identical particles (every list is sorted by index)."""
    monkeypatch.chdir(tmp_path)
    results = []
    counts = []
    for reuse in (1, 0):
        set_input(n=3000, tf=1e30, dtout=1e30, treloff=1e30, nitch=1_000_000, quiet=1)
        core().sc_nene_reuse(reuse)
        try:
            ierr, msg = core().sc_start(comm_handle(), "1es", "")
            assert ierr == 0, msg
            b0, r0 = core().sc_nene_counts()
            v0 = core().sc_nene_volatile()
            for _ in range(30):
                core().sc_step()
            b1, r1 = core().sc_nene_counts()
            volatile = core().sc_nene_volatile() - v0
            n, _ = core().sc_npart()
            results.append(core().sc_get_particles(n))
            core().sc_finish()
        finally:
            core().sc_nene_reuse(1)
        counts.append((b1 - b0, r1 - r0, volatile))
    assert counts[0][1] > 10, f"the lists were reused only {counts[0][1]} times in 30 steps"
    assert counts[0][2] > 0, "no owner was searched afresh: the fast-particle path was not tried"
    assert counts[1][1] == 0
    for got, want in zip(results[0], results[1], strict=True):
        np.testing.assert_array_equal(got, want)
