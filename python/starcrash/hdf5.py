"""StarCrash dumps as HDF5 snapshots in the GADGET / SWIFT layout, and back.

``dump_to_hdf5`` writes one snapshot file that ``yt.load()`` and ``pynbody.load()`` open with
their GADGET-HDF5 readers, no custom code needed:

* ``/Header`` attributes: NumPart_ThisFile, NumPart_Total, NumPart_Total_HighWord (all gas:
  [N, 0, 0, 0, 0, 0]), MassTable (zeros: masses are per particle), Time (T), Redshift = 0,
  BoxSize = 0 (an isolated, non-periodic system: yt then takes the box from the particles),
  NumFilesPerSnapshot = 1, Omega0 = OmegaLambda = 0 and HubbleParam = 1 (not cosmological),
  Flag_Sfr, Flag_Cooling, Flag_StellarAge, Flag_Metals, Flag_Feedback = 0,
  Flag_DoublePrecision (1 for 8-byte dumps), and Code = 'StarCrash'.
* ``/PartType0`` datasets (float32 for legacy 4-byte dumps, float64 for 8-byte dumps, so the
  values are the dump's own): Coordinates (x, y, z), Velocities (the leapfrog v, half a step
  ahead of the positions, spec §10.4), Masses, SmoothingLength (h), Density (rho),
  InternalEnergy (u = A rho^(GAM-1)/(GAM-1), specific), ParticleIDs (1..N, uint64), and the
  StarCrash quantities EntropicFunction (A, P = A rho^GAM), EntropicFunctionRate (dA/dt),
  GravitationalPotential, Accelerations (total dv/dt), GravitationalAccelerations (g) and
  CoordinateVelocities (u = dx/dt, equal to v without radiation reaction).
* Every dataset carries HDF5's Fletcher-32 checksum filter (chunked storage), so a chunk damaged
  after it was written fails to read (:func:`hdf5_to_dump` raises :class:`HDF5Error`) instead
  of giving wrong numbers; every HDF5 reader (h5py, yt, pynbody, h5dump) verifies it.
* ``/StarCrash`` group: every header field of the legacy dump as an attribute (N, NNOPT, ...,
  Q2), plus RealSize and ByteOrder, so that :func:`hdf5_to_dump` rebuilds the dump exactly:
  an 8-byte (or 4-byte) dump -> HDF5 -> dump round trip is bit-identical.
* Dumps with the physics record (NINTVAR = 2, NEOS = 1; :class:`starcrash.io.Dump`) add the
  /StarCrash attributes NEOS, NINTVAR, MUNIT, RUNIT and, for NEOS = 1, the dataset
  /PartType0/MeanMolecularWeight; EntropicFunction then holds the dump's A field, which is u
  for NINTVAR = 2 (InternalEnergy is u in both cases). Point masses (MCO) are the dataset
  /StarCrash/PointMasses (k, 11: m, x, y, z, vx, vy, vz, h, ax, ay, az), for the round trip.

Units are StarCrash code units (G = 1). The files carry no unit metadata; yt and pynbody then
label lengths, masses and velocities with GADGET's default units (kpc, 1e10 Msun, km/s), so
read the numbers as code units (yt: ``.to('code_length')`` etc., or ``.d``).
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Union

import numpy as np

from . import io as scio

PathLike = Union[str, "os.PathLike[str]"]

__all__ = [
    "HDF5Error",
    "dump_to_hdf5",
    "hdf5_name_for",
    "hdf5_to_dump",
    "is_starcrash_hdf5",
]

#: PartType0 datasets that carry the 21 particle fields of a dump: name -> dump fields.
_DATASETS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("Coordinates", ("x", "y", "z")),
    ("Velocities", ("vx", "vy", "vz")),
    ("Masses", ("am",)),
    ("SmoothingLength", ("hp",)),
    ("Density", ("rho",)),
    ("EntropicFunction", ("a",)),
    ("EntropicFunctionRate", ("adot",)),
    ("GravitationalPotential", ("grpot",)),
    ("Accelerations", ("vxdot", "vydot", "vzdot")),
    ("GravitationalAccelerations", ("gx", "gy", "gz")),
    ("CoordinateVelocities", ("ux", "uy", "uz")),
)

_FLAGS = ("Flag_Sfr", "Flag_Cooling", "Flag_StellarAge", "Flag_Metals", "Flag_Feedback")


class HDF5Error(ValueError):
    """An HDF5 file is not a StarCrash snapshot; the message names the file and what is missing."""


def _h5py():
    try:
        import h5py
    except ImportError as exc:  # pragma: no cover - h5py is a dependency
        raise HDF5Error(f"h5py is needed for HDF5 snapshots: {exc}") from None
    return h5py


def hdf5_name_for(dump_path: PathLike) -> Path:
    """The snapshot name beside a dump: outNNN.sph -> snapshot_NNN.hdf5, other.sph -> other.hdf5."""
    p = Path(os.fspath(dump_path))
    m = re.fullmatch(r"out(\d+)\.sph", p.name)
    if m:
        return p.with_name(f"snapshot_{m.group(1)}.hdf5")
    return p.with_suffix(".hdf5")


def _internal_energy(dump: scio.Dump) -> np.ndarray:
    if dump.nintvar != 2 and float(dump.gam) == 1.0:
        return np.zeros(dump.n)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        return dump.u


def dump_to_hdf5(dump: scio.Dump, path: PathLike) -> None:
    """Write ``dump`` as a GADGET-layout HDF5 snapshot ``path`` (layout in the module docstring).

    The file is written to a temporary name and renamed, so a reader never sees half a file.
    """
    h5py = _h5py()
    target = Path(os.fspath(path))
    real = np.float64 if int(dump.realsize) == 8 else np.float32
    n = int(dump.n)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    try:
        with h5py.File(tmp, "w") as f:
            hdr = f.create_group("Header")
            counts = np.array([n, 0, 0, 0, 0, 0], dtype=np.uint32)
            hdr.attrs["NumPart_ThisFile"] = counts
            hdr.attrs["NumPart_Total"] = counts
            hdr.attrs["NumPart_Total_HighWord"] = np.zeros(6, dtype=np.uint32)
            hdr.attrs["MassTable"] = np.zeros(6, dtype=np.float64)
            hdr.attrs["Time"] = np.float64(dump.t)
            hdr.attrs["Redshift"] = np.float64(0.0)
            hdr.attrs["BoxSize"] = np.float64(0.0)
            hdr.attrs["NumFilesPerSnapshot"] = np.int32(1)
            hdr.attrs["Omega0"] = np.float64(0.0)
            hdr.attrs["OmegaLambda"] = np.float64(0.0)
            hdr.attrs["HubbleParam"] = np.float64(1.0)
            for flag in _FLAGS:
                hdr.attrs[flag] = np.int32(0)
            hdr.attrs["Flag_DoublePrecision"] = np.int32(1 if real is np.float64 else 0)
            hdr.attrs["Code"] = np.bytes_(b"StarCrash")

            gas = f.create_group("PartType0")
            for name, cols in _DATASETS:
                arr = np.column_stack([np.asarray(getattr(dump, c)) for c in cols]) \
                    if len(cols) > 1 else np.asarray(getattr(dump, cols[0]))
                gas.create_dataset(name, data=arr.astype(real), fletcher32=True)
            gas.create_dataset("InternalEnergy", data=_internal_energy(dump).astype(real),
                               fletcher32=True)
            gas.create_dataset("ParticleIDs", data=np.arange(1, n + 1, dtype=np.uint64),
                               fletcher32=True)
            if dump.neos == 1:
                gas.create_dataset("MeanMolecularWeight", data=dump.molweight.astype(real),
                                   fletcher32=True)

            sc = f.create_group("StarCrash")
            for name, kind in scio.HEADER_FIELDS:
                value = getattr(dump, name)
                key = name.upper()
                if kind == "i":
                    sc.attrs[key] = np.int32(value)
                elif kind == "r":
                    sc.attrs[key] = real(value)
                else:
                    sc.attrs[key] = np.asarray(value, dtype=np.float64).astype(real)
            if len(dump.ptmass):
                sc.create_dataset("PointMasses", data=np.hstack([dump.ptmass, dump.ptmass_acc])
                                  .astype(real))
            if dump.has_physics_record:
                sc.attrs["NEOS"] = np.int32(dump.neos)
                sc.attrs["NINTVAR"] = np.int32(dump.nintvar)
                sc.attrs["MUNIT"] = real(dump.munit)
                sc.attrs["RUNIT"] = real(dump.runit)
            sc.attrs["RealSize"] = np.int32(dump.realsize)
            sc.attrs["ByteOrder"] = np.bytes_(dump.byteorder.encode("ascii"))
            sc.attrs["Units"] = np.bytes_(b"StarCrash code units, G = 1")
        os.replace(tmp, target)
    except BaseException:
        if tmp.exists():
            tmp.unlink()
        raise


def is_starcrash_hdf5(path: PathLike) -> bool:
    """True when ``path`` is an HDF5 file with the /StarCrash group written by dump_to_hdf5."""
    h5py = _h5py()
    try:
        with h5py.File(os.fspath(path), "r") as f:
            return "StarCrash" in f and "PartType0" in f
    except OSError:
        return False


def hdf5_to_dump(path: PathLike) -> scio.Dump:
    """Read a snapshot written by :func:`dump_to_hdf5` back into a :class:`starcrash.io.Dump`.

    The header comes from the /StarCrash attributes and the 21 particle arrays from PartType0;
    RealSize and ByteOrder become the dump's layout, so ``write_dump`` reproduces the original
    file bit for bit. Raises :class:`HDF5Error` naming the file and the missing item.
    """
    h5py = _h5py()
    p = os.fspath(path)
    try:
        f = h5py.File(p, "r")
    except OSError as exc:
        raise HDF5Error(f"{p}: cannot open as HDF5: {exc}") from None
    with f:
        if "StarCrash" not in f:
            raise HDF5Error(f"{p}: no /StarCrash group (not written by starcrash convert, so "
                            f"the legacy header cannot be rebuilt)")
        if "PartType0" not in f:
            raise HDF5Error(f"{p}: no /PartType0 group")
        sc = f["StarCrash"].attrs
        kwargs: dict = {}
        for name, kind in scio.HEADER_FIELDS:
            key = name.upper()
            if key not in sc:
                raise HDF5Error(f"{p}: /StarCrash attribute {key} missing")
            value = sc[key]
            if kind == "i":
                kwargs[name] = int(value)
            elif kind == "r":
                kwargs[name] = float(value)
            else:
                kwargs[name] = np.asarray(value, dtype=np.float64).reshape(6)
        n = kwargs["n"]
        gas = f["PartType0"]
        for name, cols in _DATASETS:
            if name not in gas:
                raise HDF5Error(f"{p}: /PartType0/{name} missing")
            try:
                arr = np.asarray(gas[name][...], dtype=np.float64)
            except OSError as exc:  # a Fletcher-32 mismatch: the chunk was damaged
                raise HDF5Error(f"{p}: /PartType0/{name} cannot be read (damaged file?): "
                                f"{exc}") from None
            want = (n, len(cols)) if len(cols) > 1 else (n,)
            if arr.shape != want:
                raise HDF5Error(f"{p}: /PartType0/{name} has shape {arr.shape}, expected {want}")
            if len(cols) == 1:
                kwargs[cols[0]] = arr.copy()
            else:
                for j, c in enumerate(cols):
                    kwargs[c] = arr[:, j].copy()
        if "PointMasses" in f["StarCrash"]:
            ptm = np.asarray(f["StarCrash/PointMasses"][...], dtype=np.float64).reshape(-1, 11)
            kwargs.update(ptmass=ptm[:, :8].copy(), ptmass_acc=ptm[:, 8:].copy())
        if "NINTVAR" in sc:
            kwargs.update(neos=int(sc["NEOS"]), nintvar=int(sc["NINTVAR"]),
                          munit=float(sc["MUNIT"]), runit=float(sc["RUNIT"]))
            if kwargs["neos"] == 1:
                if "MeanMolecularWeight" not in gas:
                    raise HDF5Error(f"{p}: /PartType0/MeanMolecularWeight missing (NEOS=1)")
                kwargs["molweight"] = np.asarray(gas["MeanMolecularWeight"][...],
                                                 dtype=np.float64)
        realsize = int(sc.get("RealSize", 8))
        bo = sc.get("ByteOrder", b"<")
        bo = bo.decode("ascii") if isinstance(bo, bytes) else str(bo)
    if realsize not in (4, 8) or bo not in ("<", ">"):
        raise HDF5Error(f"{p}: /StarCrash RealSize={realsize} / ByteOrder={bo!r} not valid")
    return scio.Dump(**kwargs, realsize=realsize, byteorder=bo)
