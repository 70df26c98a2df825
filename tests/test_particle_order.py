"""The memory order of the particles (PARTICLEORDER, fortran/particle_order.f90).

With PARTICLEORDER = 1 (the default) the core keeps particles whose numbering is not local in
space (Monte Carlo stars) in a spatial order (slabs, a Morton curve within each), star by star,
renewed every 25 iterations and after each outNNN.sph; a local numbering (lattice stars) is
kept; every output gives the user's numbering. These tests check that the order is a spatial
one and hidden (the dumps and the Python API give the user's numbering), that it changes the
results by round-off only (against PARTICLEORDER = 0, StarCrash 1.0's order), that a binary's
stars keep their blocks of slots, that 8-byte restarts stay bit-exact from a checkpoint at any
iteration (restart.aux keeps the order) and from an outNNN.sph (the order is made from its
positions), and that a lattice star keeps its order and its bits.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from corehelp import DEFAULTS, core, run_exe, write_init, write_input
from starcrash import io as scio

FIELDS = ("x", "y", "z", "vx", "vy", "vz", "am", "hp", "rho", "vxdot", "vydot", "vzdot", "a",
          "grpot")


def _ok(proc) -> None:
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]


def _fields(dump: scio.Dump) -> np.ndarray:
    return np.stack([np.asarray(getattr(dump, f), dtype=float) for f in FIELDS])


def _dumps(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(d.glob("out*.sph"))}


def _start(code: str, **overrides: float | int) -> tuple[int, int, np.ndarray]:
    """sc_start of a new run with setup `code` in the current folder (the DEFAULTS, overridden):
    N, NLEFT and the core's memory order (sc_particle_order: the user's number in each slot)."""
    from mpi4py import MPI

    c = core()
    args = dict(DEFAULTS)
    args.update(overrides)
    c.sc_set_input(**args)
    ierr, msg = c.sc_start(MPI.COMM_WORLD.py2f(), code, "")
    assert ierr == 0, msg
    n, nleft = c.sc_npart()
    return int(n), int(nleft), np.asarray(c.sc_particle_order(n))


# Validation V118 (README)
def test_order_is_spatial_and_hidden(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """1em (Monte Carlo particles: the setup's order is random in space), 2000 particles: the
    core's order is a permutation whose neighbours in memory are neighbours in space (more than
    80% of the particles in consecutive slots within 2 h of each other, against less than 5% in
    the user's numbering, a random order), and after a step the Python API (sc_get_particles)
    and the dump out000.sph both give the values in the user's numbering, equal to each other to
    the bit (8-byte dump) and to a PARTICLEORDER = 0 run's to round-off."""
    c = core()
    results = {}
    for po in (1, 0):
        d = tmp_path / f"po{po}"
        d.mkdir()
        monkeypatch.chdir(d)
        n, _, users = _start("1em", n=2000, tf=10.0, dtout=-1, dumpbytes=8, particleorder=po)
        c.sc_step()
        api = np.stack(c.sc_get_particles(n)[:10])
        c.sc_finish()
        results[po] = (users, api, scio.read_dump(d / "out000.sph"))
    users, api, dump = results[1]
    assert sorted(users) == list(range(1, 2001))
    assert np.array_equal(results[0][0], np.arange(1, 2001))
    pos = np.stack([dump.x, dump.y, dump.z], axis=1)
    h = np.asarray(dump.hp)

    def near(order: np.ndarray) -> float:
        """The fraction of consecutive particles of `order` within 2 h of each other."""
        step = np.linalg.norm(np.diff(pos[order - 1], axis=0), axis=1)
        return float(np.mean(step < 2 * h[order[:-1] - 1]))

    assert near(np.arange(1, 2001)) < 0.05 and near(users) > 0.8
    names = ("x", "y", "z", "vx", "vy", "vz", "am", "hp", "a", "rho")
    np.testing.assert_array_equal(api, np.stack([np.asarray(getattr(dump, k)) for k in names]))
    legacy = results[0][2]
    a, b = _fields(dump), _fields(legacy)
    scale = np.max(np.abs(b), axis=1, keepdims=True)
    assert np.max(np.abs(a - b) / scale) < 1e-10
    assert not np.array_equal(a, b)  # the sums did run in another order


# Validation V119 (README)
def test_reordered_run_agrees_with_the_given_order(tmp_path: Path) -> None:
    """1em, 3000 particles, NAV = 2, to t = 1.5 (74 steps, past the renewals at NIT = 25, 50
    and after each dump), on 2 ranks: every dump agrees with the PARTICLEORDER = 0 run's to
    round-off (1e-10 of each field's largest value), energy.sph to its 7 printed digits."""
    out = {}
    for po in (1, 0):
        d = tmp_path / f"po{po}"
        d.mkdir()
        write_input(d / "sph.input", n=3000, tf=1.5, dtout=0.5, nav=2, alpha=1.0, beta=2.0,
                    eta2=0.01, nrelax=0, dumpbytes=8, particleorder=po)
        write_init(d / "sph.init", "1em")
        proc = run_exe(d, nranks=2)
        _ok(proc)
        # the log says so, once
        assert proc.stdout.count(" ORDER: the particles go in spatial order") == po
        out[po] = d
    e1 = scio.read_energy(out[1] / "energy.sph")
    e0 = scio.read_energy(out[0] / "energy.sph")
    assert len(e1) == len(e0) and len(e1) > 50
    np.testing.assert_allclose(e1["etot"], e0["etot"], rtol=1e-6, atol=0)
    names = sorted(p.name for p in out[0].glob("out*.sph"))
    assert names == sorted(p.name for p in out[1].glob("out*.sph")) and len(names) >= 3
    for name in names:
        a = _fields(scio.read_dump(out[1] / name))
        b = _fields(scio.read_dump(out[0] / name))
        scale = np.max(np.abs(b), axis=1, keepdims=True)
        assert np.max(np.abs(a - b) / scale) < 1e-10, name


# Validation V120 (README)
def test_restarts_stay_bit_exact(tmp_path: Path) -> None:
    """1em, 2000 particles, 8-byte dumps, NAV = 2: a run stopped at TF = 0.8 (its last checkpoint
    at a NITCH = 7 multiple between two renewals of the order) and resumed from restart.sph with
    restart.aux (which holds the order: FLAGS bit 4) writes every later dump bit for bit as the
    uninterrupted run; so does a run without AV resumed from one of its outNNN.sph."""
    base = dict(n=2000, dtout=0.4, nav=2, alpha=1.0, beta=2.0, eta2=0.01, nrelax=0,
                dumpbytes=8, nitch=7)
    full = tmp_path / "full"
    full.mkdir()
    write_input(full / "sph.input", tf=2.0, **base)
    write_init(full / "sph.init", "1em")
    _ok(run_exe(full))
    part = tmp_path / "part"
    part.mkdir()
    write_input(part / "sph.input", tf=0.8, **base)
    write_init(part / "sph.init", "1em")
    _ok(run_exe(part))
    aux = scio.read_restart_aux(part / "restart.aux")
    assert aux.order is not None and aux.nit % 7 == 0 and aux.nit % 25 != 0
    assert sorted(aux.order) == list(range(1, aux.n + 1))
    assert not np.array_equal(aux.order, np.arange(1, aux.n + 1))
    shutil.copy(full / "sph.input", part / "sph.input")
    _ok(run_exe(part))
    later = [n for n in _dumps(full) if int(n[3:6]) > 2]
    assert later
    for name in later:
        assert (part / name).read_bytes() == (full / name).read_bytes(), name
    # from an outNNN.sph (exact without AV only: the first TSTEP of NAV > 0 needs restart.aux's
    # signal speeds): the order comes from the dump's positions, as the writer's did
    plain = dict(base, nav=0, alpha=0.0, beta=0.0, eta2=0.0, tf=2.0)
    full0 = tmp_path / "full0"
    full0.mkdir()
    write_input(full0 / "sph.input", **plain)
    write_init(full0 / "sph.init", "1em")
    _ok(run_exe(full0))
    again = tmp_path / "again"
    again.mkdir()
    shutil.copy(full0 / "sph.input", again / "sph.input")
    shutil.copy(full0 / "out002.sph", again / "restart.sph")
    _ok(run_exe(again))
    later0 = [n for n in _dumps(full0) if int(n[3:6]) > 2]
    assert later0
    for name in later0:
        assert (again / name).read_bytes() == (full0 / name).read_bytes(), name


# Validation V121 (README)
def test_binary_stars_keep_their_blocks(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A 2cm binary (two Monte Carlo stars of 800 particles, corotating relaxation, then free):
    the reordered slots 1..NLEFT hold exactly star 1's particles (so RELAX, CMADJ and BIOUT keep
    their index ranges), and energy.sph and biout.sph agree with the PARTICLEORDER = 0 run's to
    round-off."""
    corot = dict(n=800, nrelax=2, trelax=1.0, sep0=3.0, ngr=1, xgrmin=-2.7, xgrmax=2.7,
                 ygrmin=-2.7, ygrmax=2.7, zgrmin=-1.3, zgrmax=1.3, xgrlim=2.7, ygrlim=2.7,
                 zgrlim=1.3, nnopt=32)
    monkeypatch.chdir(tmp_path)
    n, nleft, users = _start("2cm", tf=1.0, **corot)
    core().sc_finish()
    assert (n, nleft) == (1600, 800)
    assert sorted(users[:nleft]) == list(range(1, nleft + 1))
    assert not np.array_equal(users, np.arange(1, n + 1))
    out = {}
    for po in (1, 0):
        d = tmp_path / f"po{po}"
        d.mkdir()
        write_input(d / "sph.input", tf=3.0, dtout=1.0, treloff=1.5, particleorder=po, **corot)
        write_init(d / "sph.init", "2cm")
        _ok(run_exe(d, nranks=2))
        out[po] = d
    for name, col in (("energy.sph", "etot"), ("biout.sph", None)):
        reader = scio.read_energy if col else scio.read_biout
        r1, r0 = reader(out[1] / name), reader(out[0] / name)
        assert len(r1) == len(r0) and len(r1) > 5, name
        for field in ([col] if col else r0.dtype.names):
            np.testing.assert_allclose(r1[field], r0[field], rtol=1e-6, atol=1e-9,
                                       err_msg=f"{name} {field}")


# Validation V122 (README)
def test_local_numbering_keeps_its_order_and_bits(tmp_path: Path) -> None:
    """A 1es lattice star (N = 4000 requested, 1961 particles; 89% of consecutive particles are
    neighbours, above the 40% below which the core reorders) relaxed to t = 1 on 2 ranks: with
    PARTICLEORDER = 1 every file is byte for byte that of PARTICLEORDER = 0 (the legacy order and
    bits), and the log says nothing of an order."""
    out = {}
    for po in (1, 0):
        d = tmp_path / f"po{po}"
        d.mkdir()
        write_input(d / "sph.input", n=4000, tf=1.0, dtout=0.5, particleorder=po)
        write_init(d / "sph.init", "1es")
        proc = run_exe(d, nranks=2)
        _ok(proc)
        assert "ORDER:" not in proc.stdout
        out[po] = {p.name: p.read_bytes() for p in sorted(d.iterdir())
                   if p.is_file() and p.name != "sph.input"}
    assert sorted(out[1]) == sorted(out[0]) and any(n.startswith("out") for n in out[0])
    for name, data in out[0].items():
        assert out[1][name] == data, name
