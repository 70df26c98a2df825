"""HDF5 snapshots in the GADGET/SWIFT layout: exact round trips, the layout itself, and that yt
and pynbody open them with the dump's total mass, centre of mass and density range."""

from __future__ import annotations

import warnings
from pathlib import Path

import h5py
import numpy as np
import pytest

from conftest import reference_file, require_module
from corehelp import run_cli
from starcrash import hdf5
from starcrash import io as scio


def _random_dump(realsize: int, byteorder: str, n: int = 257, nleft: int = 100) -> scio.Dump:
    """A dump whose every REAL uses all the bits of its size (random values, rounded to float32
    for a 4-byte dump)."""
    rng = np.random.default_rng(7)

    def real(x):
        x = np.asarray(x, dtype=np.float64)
        return x.astype(np.float32).astype(np.float64) if realsize == 4 else x

    kw: dict = {}
    for name, kind in scio.HEADER_FIELDS:
        if kind == "i":
            kw[name] = int(rng.integers(-1000, 1000))
        elif kind == "r":
            kw[name] = float(real(rng.normal()))
        else:
            kw[name] = real(rng.normal(size=6))
    kw.update(n=n, nleft=nleft, gam=float(real(5.0 / 3.0)))
    for name in scio.PARTICLE_FIELDS:
        kw[name] = real(rng.normal(size=n))
    for name in ("am", "rho", "a"):
        kw[name] = real(rng.uniform(0.1, 1.0, size=n))
    return scio.Dump(**kw, realsize=realsize, byteorder=byteorder)


# Validation V47 (README)
@pytest.mark.parametrize("realsize,byteorder", [(8, "<"), (8, ">"), (4, "<"), (4, ">")])
def test_round_trip_is_bit_identical(tmp_path: Path, realsize: int, byteorder: str) -> None:
    src = tmp_path / "out007.sph"
    scio.write_dump(src, _random_dump(realsize, byteorder))
    snap = tmp_path / "snapshot_007.hdf5"
    hdf5.dump_to_hdf5(scio.read_dump(src), snap)
    back = tmp_path / "back.sph"
    scio.write_dump(back, hdf5.hdf5_to_dump(snap))
    assert back.read_bytes() == src.read_bytes()


# Validation V47 (README)
def test_round_trip_of_the_reference_dump(tmp_path: Path) -> None:
    src = reference_file("1es", "out010.sph")
    snap = tmp_path / "s.hdf5"
    hdf5.dump_to_hdf5(scio.read_dump(src), snap)
    back = tmp_path / "back.sph"
    scio.write_dump(back, hdf5.hdf5_to_dump(snap))
    assert back.read_bytes() == src.read_bytes()


def test_gadget_layout(tmp_path: Path) -> None:
    d = scio.read_dump(reference_file("1es", "out010.sph"))
    snap = tmp_path / "snapshot_010.hdf5"
    hdf5.dump_to_hdf5(d, snap)
    with h5py.File(snap, "r") as f:
        h = f["Header"].attrs
        assert list(h["NumPart_ThisFile"]) == [d.n, 0, 0, 0, 0, 0]
        assert list(h["NumPart_Total"]) == [d.n, 0, 0, 0, 0, 0]
        assert list(h["NumPart_Total_HighWord"]) == [0] * 6
        assert list(h["MassTable"]) == [0.0] * 6
        assert h["Time"] == d.t and h["Redshift"] == 0.0 and h["BoxSize"] == 0.0
        assert h["NumFilesPerSnapshot"] == 1 and h["Flag_DoublePrecision"] == 0
        for flag in ("Flag_Sfr", "Flag_Cooling", "Flag_StellarAge", "Flag_Metals",
                     "Flag_Feedback"):
            assert h[flag] == 0
        g = f["PartType0"]
        n = d.n
        for name, shape in (("Coordinates", (n, 3)), ("Velocities", (n, 3)), ("Masses", (n,)),
                            ("SmoothingLength", (n,)), ("Density", (n,)),
                            ("InternalEnergy", (n,)), ("ParticleIDs", (n,)),
                            ("EntropicFunction", (n,)), ("GravitationalPotential", (n,)),
                            ("Accelerations", (n, 3))):
            assert g[name].shape == shape, name
        assert g["Coordinates"].dtype == np.float32
        np.testing.assert_array_equal(g["ParticleIDs"][...], np.arange(1, n + 1))
        np.testing.assert_array_equal(g["Coordinates"][:, 1], d.y.astype(np.float32))
        u = d.a * d.rho ** (d.gam - 1) / (d.gam - 1)
        np.testing.assert_allclose(g["InternalEnergy"][...], u, rtol=1e-6)
        sc = f["StarCrash"].attrs
        assert sc["N"] == d.n and sc["NNOPT"] == d.nnopt and sc["RealSize"] == 4
        assert float(sc["GAM"]) == d.gam and sc["Q2"].shape == (6,)


def test_not_a_starcrash_snapshot(tmp_path: Path) -> None:
    other = tmp_path / "other.hdf5"
    with h5py.File(other, "w") as f:
        f.create_group("Header")
    with pytest.raises(hdf5.HDF5Error, match="other.hdf5.*StarCrash"):
        hdf5.hdf5_to_dump(other)
    proc = run_cli(["convert", str(other), "--to", "sph"])
    assert proc.returncode == 2 and "StarCrash" in proc.stderr


# ---------------------------------------------------------------------------------------------
# yt and pynbody (installed in the test environment: pip install yt pynbody)
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def snapshot(tmp_path_factory) -> tuple[Path, scio.Dump]:
    d = scio.read_dump(reference_file("1es", "out010.sph"))
    snap = tmp_path_factory.mktemp("snap") / "snapshot_010.hdf5"
    hdf5.dump_to_hdf5(d, snap)
    return snap, d


def _expected(d: scio.Dump) -> tuple[float, np.ndarray, float, float]:
    m = np.asarray(d.am)
    return float(m.sum()), (d.pos * m[:, None]).sum(axis=0) / m.sum(), float(d.rho.min()), \
        float(d.rho.max())


# Validation V48 (README)
def test_yt_opens_the_snapshot(snapshot: tuple[Path, scio.Dump]) -> None:
    yt = require_module("yt")
    snap, d = snapshot
    yt.set_log_level(40)
    ds = yt.load(str(snap))
    assert type(ds).__name__ == "GadgetHDF5Dataset"
    assert float(ds.current_time.to("code_time").d) == pytest.approx(d.t)
    ad = ds.all_data()
    m = ad["PartType0", "Masses"].to("code_mass").d
    x = ad["PartType0", "Coordinates"].to("code_length").d
    rho = ad["PartType0", "Density"].to("code_mass/code_length**3").d
    mtot, com, rmin, rmax = _expected(d)
    assert m.sum() == pytest.approx(mtot, rel=1e-6)
    np.testing.assert_allclose((m[:, None] * x).sum(axis=0) / m.sum(), com, atol=1e-6)
    assert rho.min() == pytest.approx(rmin, rel=1e-6)
    assert rho.max() == pytest.approx(rmax, rel=1e-6)
    assert len(m) == d.n


# Validation V48 (README)
def test_pynbody_opens_the_snapshot(snapshot: tuple[Path, scio.Dump]) -> None:
    pynbody = require_module("pynbody")
    snap, d = snapshot
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # "no unit information": code units, see hdf5.py
        s = pynbody.load(str(snap))
        assert type(s).__name__ == "GadgetHDFSnap"
        assert len(s) == len(s.gas) == d.n
        m = np.asarray(s.gas["mass"], dtype=np.float64)
        x = np.asarray(s.gas["pos"], dtype=np.float64)
        rho = np.asarray(s.gas["rho"], dtype=np.float64)
    mtot, com, rmin, rmax = _expected(d)
    assert m.sum() == pytest.approx(mtot, rel=1e-6)
    np.testing.assert_allclose((m[:, None] * x).sum(axis=0) / m.sum(), com, atol=1e-6)
    assert rho.min() == pytest.approx(rmin, rel=1e-6)
    assert rho.max() == pytest.approx(rmax, rel=1e-6)


# Validation V64 (README)
def test_fletcher32_detects_a_damaged_chunk(tmp_path: Path) -> None:
    """Validation row 'HDF5 snapshots with Fletcher-32': every dataset has the filter, and one
    flipped byte in the stored Coordinates makes the read fail with HDF5Error naming the file."""
    path = tmp_path / "snap.hdf5"
    hdf5.dump_to_hdf5(_random_dump(8, "<"), path)
    with h5py.File(path, "r") as f:
        gas = f["PartType0"]
        assert all(gas[name].fletcher32 for name in gas)
        offset = gas["Coordinates"].id.get_chunk_info(0).byte_offset
    assert hdf5.hdf5_to_dump(path).n == 257
    b = bytearray(path.read_bytes())
    b[offset + 100] ^= 0x01
    path.write_bytes(bytes(b))
    with pytest.raises(hdf5.HDF5Error, match=rf"^{path}: /PartType0/Coordinates cannot be read"):
        hdf5.hdf5_to_dump(path)


def test_physics_record_round_trip(tmp_path: Path) -> None:
    """A NEOS = 1 dump (u in A, per-particle mu, a point mass): dump -> HDF5 -> dump is
    bit-identical, and InternalEnergy is u itself."""
    n = 5
    rng = np.random.default_rng(3)
    d = scio.Dump(n=n, nleft=n, gam=5.0 / 3.0, neos=1, nintvar=2, munit=2e33, runit=7e10,
                  molweight=rng.uniform(0.5, 1.3, n), realsize=8,
                  ptmass=rng.normal(size=(1, 8)), ptmass_acc=rng.normal(size=(1, 3)),
                  **{f: rng.normal(size=n) for f in scio.PARTICLE_FIELDS})
    src = tmp_path / "out001.sph"
    scio.write_dump(src, d)
    h5 = tmp_path / "snap.hdf5"
    hdf5.dump_to_hdf5(scio.read_dump(src), h5)
    back = hdf5.hdf5_to_dump(h5)
    assert back.neos == 1 and back.nintvar == 2 and back.munit == 2e33
    scio.write_dump(tmp_path / "back.sph", back)
    assert (tmp_path / "back.sph").read_bytes() == src.read_bytes()
    with h5py.File(h5, "r") as f:
        np.testing.assert_array_equal(f["PartType0/InternalEnergy"][...], d.a)
