"""Readers and writers for the file formats of StarCrash 1.0 (spec §9.11, §10).

* Binary dumps ``restart.sph`` / ``outNNN.sph`` (spec §10.4): Fortran unformatted sequential
  files with 4-byte record markers. The legacy layout has 4-byte REALs (148-byte header, 84-byte
  particle records); the 8-byte layout defined by this project keeps the same order with every
  REAL widened to float64 (256-byte header, 168-byte particle records). INTEGERs are int32 in
  both. Either byte order is read; the writer defaults to the layout the dump was read with.
* ``pos.sph`` / ``pos2.sph`` (spec §9.11): ASCII, header ``(2I6,4E15.7)`` then ``(7E15.7)``.
* History files (spec §10.2, §10.3, §10.7): ``energy.sph``, ``com.sph``, ``spin.sph``,
  ``gwdata.sph`` (``E15.7`` columns) and ``biout.sph`` (``E14.6`` columns).

Checksums: every dump written by this package or by the core gets ``<name>.sha256`` beside it
(the text of ``sha256sum``: one ``<64 hex digits>  <name>`` line per version of the file);
:func:`read_dump` verifies it when present (:func:`verify_checksum`) and refuses a damaged file,
and :func:`write_dump` keeps it valid at every moment of a rewrite (:func:`commit_with_checksum`,
the protocol of ``fortran/checksum.f90``). A dump without one (a legacy dump) is read as is.

All quantities are in code units with G = 1 (lengths, masses and times in the units of the run;
AMNS = RNS = 1 in the reference runs). Every format error raises a subclass of ``ValueError``
with a one-line message that starts with the file name.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Union

import numpy as np

PathLike = Union[str, "os.PathLike[str]"]

__all__ = [
    "BIOUT_COLUMNS",
    "COM_COLUMNS",
    "ENERGY_COLUMNS",
    "GWDATA_COLUMNS",
    "CHECKSUM_SUFFIX",
    "HEADER_FIELDS",
    "PARTICLE_FIELDS",
    "SPIN_COLUMNS",
    "Dump",
    "DumpError",
    "HistoryError",
    "Pos",
    "PosError",
    "RestartAux",
    "atomic_write_bytes",
    "checksum_path",
    "commit_with_checksum",
    "dump_nbytes",
    "pos_physics_path",
    "write_pos_physics",
    "dump_to_pos",
    "format_e",
    "format_history_line",
    "iter_dumps",
    "read_biout",
    "read_com",
    "read_dump",
    "read_energy",
    "read_gwdata",
    "read_history",
    "read_pos",
    "read_restart_aux",
    "read_spin",
    "verify_checksum",
    "write_biout",
    "write_com",
    "write_dump",
    "write_energy",
    "write_gwdata",
    "write_history",
    "write_pos",
    "write_spin",
]


class DumpError(ValueError):
    """A binary dump is malformed; the message is one line and starts with the file name."""


class PosError(ValueError):
    """A pos.sph file is malformed; the message is one line and starts with the file name."""


class HistoryError(ValueError):
    """An ASCII history file is malformed; the message names the file and the line."""


# ---------------------------------------------------------------------------------------------
# Atomic writes
# ---------------------------------------------------------------------------------------------


def atomic_write_bytes(path: PathLike, data: bytes | bytearray | memoryview) -> None:
    """Write ``data`` to ``path`` atomically.

    The bytes go to a new temporary file in the same folder, which is flushed, fsync'ed and then
    renamed over ``path`` with :func:`os.replace`, so a reader never sees a half-written file and
    a crash leaves either the old or the new file. The new file gets the usual permissions
    (0o666 minus the umask).
    """
    target = Path(os.fspath(path))
    folder = target.parent if str(target.parent) else Path(".")
    tmp = None
    fd = -1
    for attempt in range(100):
        candidate = folder / f".{target.name}.{os.getpid()}.{attempt}.tmp"
        try:
            fd = os.open(candidate, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            continue
        tmp = candidate
        break
    if tmp is None:
        raise OSError(f"{target}: cannot create a temporary file in {folder}")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    # Make the rename itself durable where the platform allows it.
    try:
        dfd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(dfd)
    except OSError:
        pass
    finally:
        os.close(dfd)


# ---------------------------------------------------------------------------------------------
# Checksum files (<name>.sha256)
# ---------------------------------------------------------------------------------------------

#: The suffix of the checksum file beside a dump: restart.sph -> restart.sph.sha256.
CHECKSUM_SUFFIX = ".sha256"
_DIGEST_RE = re.compile(r"^([0-9a-f]{64}) [ *]\S")
_MAX_DIGESTS = 8


def checksum_path(path: PathLike) -> Path:
    """The checksum file of ``path``: ``<path>.sha256`` in the same folder."""
    return Path(os.fspath(path) + CHECKSUM_SUFFIX)


def _read_digests(side: Path) -> list[str]:
    """The digests of a checksum file (lines ``<64 hex>  name``; others are skipped)."""
    out = []
    with open(side, "rb") as fh:
        for raw in fh.read().decode(errors="replace").splitlines():
            m = _DIGEST_RE.match(raw)
            if m:
                out.append(m.group(1))
                if len(out) == _MAX_DIGESTS:
                    break
    return out


def verify_checksum(path: PathLike, data: bytes | None = None) -> bool:
    """Check ``path`` (or its bytes ``data``) against ``<path>.sha256``.

    Returns True when a line of the checksum file gives its SHA-256 (the name on the line is
    not compared), False when there is no checksum file (a legacy dump). Raises
    :class:`DumpError` (one line naming the file) when no line matches or the checksum file has
    no valid line; the messages are those of starcrash.x.
    """
    p = os.fspath(path)
    side = checksum_path(p)
    try:
        digests = _read_digests(side)
    except FileNotFoundError:
        return False
    except OSError as exc:
        raise DumpError(f"{side}: cannot read: {exc.strerror or exc}") from None
    if not digests:
        raise DumpError(f"{side}: not a checksum file (expected lines '<64 hex digits>  NAME', "
                        f"as sha256sum writes)")
    if data is None:
        with open(p, "rb") as fh:
            data = fh.read()
    if hashlib.sha256(data).hexdigest() not in digests:
        raise DumpError(f"{p}: does not match its checksum in {side} (changed after it was "
                        f"written: damaged storage, or replaced by another file; delete {side} "
                        f"to use it anyway)")
    return True


def commit_with_checksum(path: PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically with ``<path>.sha256`` valid at every moment.

    The protocol of ``fortran/checksum.f90``: before the file is replaced, the checksum file
    lists the new digest (and, when a file with a checksum is in place, its old digests too);
    after it, the new digest alone. A file in place without a checksum file (a legacy dump)
    gets its checksum file after the rename only.
    """
    target = Path(os.fspath(path))
    side = checksum_path(target)
    digest = hashlib.sha256(data).hexdigest()
    line = f"{digest}  {target.name}\n"
    have_file, have_side = target.exists(), side.exists()
    final_written = False
    if not (have_file and not have_side):
        old: list[str] = []
        if have_file:
            try:
                old = _read_digests(side)[: _MAX_DIGESTS - 1]
            except OSError:
                old = []
        text = line + "".join(f"{d}  {target.name}\n" for d in old)
        atomic_write_bytes(side, text.encode())
        final_written = not old
    atomic_write_bytes(target, data)
    if not final_written:
        atomic_write_bytes(side, line.encode())


# ---------------------------------------------------------------------------------------------
# Binary dumps (spec §10.4)
# ---------------------------------------------------------------------------------------------

#: Header record in file order: (name, kind) with kind 'i' = int32 and 'r' = REAL (4 or 8 bytes).
#: ``q2`` expands to the six STF components Q2XX, Q2XY, Q2XZ, Q2YY, Q2YZ, Q2ZZ.
HEADER_FIELDS: tuple[tuple[str, str], ...] = (
    ("n", "i"), ("nnopt", "i"),
    ("hmin", "r"), ("hmax", "r"), ("gam", "r"), ("sep0", "r"), ("tf", "r"), ("dtout", "r"),
    ("nout", "i"), ("nleft", "i"), ("nit", "i"),
    ("t", "r"),
    ("nav", "i"),
    ("alpha", "r"), ("beta", "r"), ("eta2", "r"),
    ("ngr", "i"),
    ("xgrmin", "r"), ("xgrmax", "r"), ("ygrmin", "r"), ("ygrmax", "r"),
    ("zgrmin", "r"), ("zgrmax", "r"), ("xgrlim", "r"), ("ygrlim", "r"), ("zgrlim", "r"),
    ("nrelax", "i"),
    ("trelax", "r"),
    ("initgr", "i"), ("ngravrad", "i"),
    ("sol", "r"),
    ("q2", "r6"),
)

#: The 21 REALs of one particle record, in file order.
PARTICLE_FIELDS: tuple[str, ...] = (
    "x", "y", "z", "am", "hp", "rho", "vx", "vy", "vz", "vxdot", "vydot", "vzdot",
    "a", "adot", "gx", "gy", "gz", "grpot", "ux", "uy", "uz",
)

_HEADER_INTS = 10
_HEADER_REALS = 27
_MARKER = 4
#: the magics of the physics record (fortran/dump_io.f90 header): without and with point masses
PHYSICS_MAGIC = b"SCPHYS01"
PHYSICS_MAGIC_PTMASS = b"SCPHYS02"
#: values per point mass in the record: m, x, y, z, vx, vy, vz, h, ax, ay, az
_PTMASS_FIELDS = 11


def _header_payload(realsize: int) -> int:
    return _HEADER_INTS * 4 + _HEADER_REALS * realsize


def _particle_payload(realsize: int) -> int:
    return len(PARTICLE_FIELDS) * realsize


def dump_nbytes(n: int, realsize: int = 4) -> int:
    """Exact size in bytes of a dump with ``n`` particles and REALs of ``realsize`` bytes.

    Header, ``n`` particle records and the (N, NLEFT) trailer, each framed by two 4-byte
    markers: 172 + 92 n bytes for 4-byte reals, 280 + 176 n for 8-byte reals.
    """
    return (_header_payload(realsize) + 2 * _MARKER) + n * (_particle_payload(realsize)
                                                             + 2 * _MARKER) + (8 + 2 * _MARKER)


def _header_dtype(bo: str, realsize: int) -> np.dtype:
    real = f"{bo}f{realsize}"
    items: list[tuple] = [("m1", f"{bo}i4")]
    for name, kind in HEADER_FIELDS:
        if kind == "i":
            items.append((name, f"{bo}i4"))
        elif kind == "r":
            items.append((name, real))
        else:
            items.append((name, real, (6,)))
    items.append(("m2", f"{bo}i4"))
    dt = np.dtype(items)
    assert dt.itemsize == _header_payload(realsize) + 2 * _MARKER
    return dt


def _particle_dtype(bo: str, realsize: int) -> np.dtype:
    return np.dtype([("m1", f"{bo}i4"), ("v", f"{bo}f{realsize}", (len(PARTICLE_FIELDS),)),
                     ("m2", f"{bo}i4")])


def _trailer_dtype(bo: str) -> np.dtype:
    return np.dtype([("m1", f"{bo}i4"), ("n", f"{bo}i4"), ("nleft", f"{bo}i4"),
                     ("m2", f"{bo}i4")])


def _empty_array() -> np.ndarray:
    return np.zeros(0, dtype=np.float64)


@dataclass
class Dump:
    """Contents of one StarCrash dump (restart.sph / outNNN.sph, spec §10.4).

    Header scalars keep the names of the original (lower case). Reals are Python floats (exact
    copies of the stored float32 or float64 values); integers are Python ints. The particle
    arrays are 1-D float64 arrays of length ``n``:

    * ``x, y, z`` positions [length]; ``am`` masses [mass]; ``hp`` smoothing lengths [length];
      ``rho`` SPH density [mass/length^3]; ``a`` entropic variable (P = A rho^GAM);
    * ``vx, vy, vz`` leapfrog velocities, half a step ahead of the positions [length/time];
    * ``vxdot, vydot, vzdot`` total accelerations [length/time^2]; ``adot`` dA/dt [A/time];
    * ``gx, gy, gz`` gravitational accelerations [length/time^2]; ``grpot`` potential
      [length^2/time^2]; ``ux, uy, uz`` coordinate velocities [length/time].

    Runs with NINTVAR = 2 or NEOS = 1 add the physics record after the trailer (read and
    written here): ``neos``, ``nintvar`` (2: ``a`` holds the specific internal energy u
    [length^2/time^2] and ``adot`` du/dt), ``munit`` [g] and ``runit`` [cm], and for NEOS = 1
    ``molweight``, the mean molecular weight of each particle; runs with point masses (MCO)
    add ``ptmass``, a (k, 8) array of m, x, y, z, vx, vy, vz, h (softening length) per point
    mass, and ``ptmass_acc`` (k, 3), their accelerations. A dump without the record has
    ``neos`` 0, ``nintvar`` 1 (``a`` is A), empty ``molweight`` and no point masses;
    :attr:`has_physics_record` says which.

    ``q2`` is the (6,) float64 array Q2XX, Q2XY, Q2XZ, Q2YY, Q2YZ, Q2ZZ. ``realsize`` (4 or 8)
    and ``byteorder`` ('<' or '>') describe the layout the dump was read with; they are the
    defaults of :func:`write_dump`.
    """

    n: int = 0
    nnopt: int = 0
    hmin: float = 0.0
    hmax: float = 0.0
    gam: float = 0.0
    sep0: float = 0.0
    tf: float = 0.0
    dtout: float = 0.0
    nout: int = 0
    nleft: int = 0
    nit: int = 0
    t: float = 0.0
    nav: int = 0
    alpha: float = 0.0
    beta: float = 0.0
    eta2: float = 0.0
    ngr: int = 0
    xgrmin: float = 0.0
    xgrmax: float = 0.0
    ygrmin: float = 0.0
    ygrmax: float = 0.0
    zgrmin: float = 0.0
    zgrmax: float = 0.0
    xgrlim: float = 0.0
    ygrlim: float = 0.0
    zgrlim: float = 0.0
    nrelax: int = 0
    trelax: float = 0.0
    initgr: int = 0
    ngravrad: int = 0
    sol: float = 0.0
    q2: np.ndarray = field(default_factory=lambda: np.zeros(6))
    x: np.ndarray = field(default_factory=_empty_array)
    y: np.ndarray = field(default_factory=_empty_array)
    z: np.ndarray = field(default_factory=_empty_array)
    am: np.ndarray = field(default_factory=_empty_array)
    hp: np.ndarray = field(default_factory=_empty_array)
    rho: np.ndarray = field(default_factory=_empty_array)
    vx: np.ndarray = field(default_factory=_empty_array)
    vy: np.ndarray = field(default_factory=_empty_array)
    vz: np.ndarray = field(default_factory=_empty_array)
    vxdot: np.ndarray = field(default_factory=_empty_array)
    vydot: np.ndarray = field(default_factory=_empty_array)
    vzdot: np.ndarray = field(default_factory=_empty_array)
    a: np.ndarray = field(default_factory=_empty_array)
    adot: np.ndarray = field(default_factory=_empty_array)
    gx: np.ndarray = field(default_factory=_empty_array)
    gy: np.ndarray = field(default_factory=_empty_array)
    gz: np.ndarray = field(default_factory=_empty_array)
    grpot: np.ndarray = field(default_factory=_empty_array)
    ux: np.ndarray = field(default_factory=_empty_array)
    uy: np.ndarray = field(default_factory=_empty_array)
    uz: np.ndarray = field(default_factory=_empty_array)
    neos: int = 0
    nintvar: int = 1
    munit: float = 1.9891e33
    runit: float = 6.9599e10
    molweight: np.ndarray = field(default_factory=_empty_array)
    ptmass: np.ndarray = field(default_factory=lambda: np.zeros((0, 8)))
    ptmass_acc: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    realsize: int = 4
    byteorder: str = "<"

    @property
    def has_physics_record(self) -> bool:
        """True when the dump carries the physics record (NINTVAR = 2 or NEOS = 1)."""
        return self.nintvar == 2 or self.neos == 1 or len(self.ptmass) > 0

    @property
    def u(self) -> np.ndarray:
        """Specific internal energy [length^2/time^2] (:func:`starcrash.analysis.
        specific_internal_energy`: ``a`` for NINTVAR = 2, else A rho^(GAM-1)/(GAM-1))."""
        from .analysis import specific_internal_energy

        return specific_internal_energy(self)

    # -- convenience views (copies, shape (n, 3)) --
    @property
    def pos(self) -> np.ndarray:
        """Positions, shape (n, 3) [length]."""
        return np.column_stack((self.x, self.y, self.z))

    @property
    def vel(self) -> np.ndarray:
        """Leapfrog velocities v, shape (n, 3) [length/time]."""
        return np.column_stack((self.vx, self.vy, self.vz))

    @property
    def uvel(self) -> np.ndarray:
        """Coordinate velocities u, shape (n, 3) [length/time]."""
        return np.column_stack((self.ux, self.uy, self.uz))

    @property
    def acc(self) -> np.ndarray:
        """Total accelerations dv/dt, shape (n, 3) [length/time^2]."""
        return np.column_stack((self.vxdot, self.vydot, self.vzdot))

    @property
    def grav(self) -> np.ndarray:
        """Gravitational accelerations, shape (n, 3) [length/time^2]."""
        return np.column_stack((self.gx, self.gy, self.gz))

    @property
    def masses(self) -> np.ndarray:
        """Particle masses (same array as ``am``) [mass]."""
        return self.am

    @property
    def total_mass(self) -> float:
        """Sum of the particle masses [mass], accumulated in float64."""
        return float(np.sum(self.am, dtype=np.float64))

    def particle_table(self) -> np.ndarray:
        """All 21 particle arrays as one (n, 21) float64 array in file order."""
        return np.column_stack([np.asarray(getattr(self, f), dtype=np.float64)
                                for f in PARTICLE_FIELDS])


def _fail(path: PathLike, msg: str) -> DumpError:
    return DumpError(f"{os.fspath(path)}: {msg}")


def read_dump(path: PathLike, verify: bool = True) -> Dump:
    """Read a StarCrash dump (spec §10.4), legacy 4-byte or 8-byte reals, either byte order.

    The byte order comes from the first record marker and the REAL size from its value (148 or
    256). Every record marker, the record sizes, N >= 1, 0 <= NLEFT <= N, the exact file length
    implied by N and the trailing (N, NLEFT) record are checked, and (``verify``) the SHA-256 of
    ``<path>.sha256`` when that file exists (:func:`verify_checksum`; a dump without one is read
    as is). Any problem raises :class:`DumpError` with a one-line message naming the file.
    """
    p = os.fspath(path)
    for _ in range(3):
        try:
            with open(p, "rb") as fh:
                inode = os.fstat(fh.fileno()).st_ino
                data = fh.read()
        except OSError as exc:
            raise _fail(p, f"cannot read: {exc.strerror or exc}") from None
        try:
            return _parse_dump(p, data, verify)
        except DumpError:
            # a run replaced the file (and its checksum file) while it was read: read again
            try:
                if os.stat(p).st_ino != inode:
                    continue
            except OSError:
                pass
            raise
    return _parse_dump(p, data, verify)


def _parse_dump(p: str, data: bytes, verify: bool) -> Dump:
    """The work of :func:`read_dump` on the bytes of the file ``p``."""
    size = len(data)
    if size < _MARKER:
        raise _fail(p, f"not a StarCrash dump (file has only {size} bytes)")
    first_le = int.from_bytes(data[:4], "little", signed=True)
    first_be = int.from_bytes(data[:4], "big", signed=True)
    sizes = {_header_payload(4): 4, _header_payload(8): 8}
    if first_le in sizes:
        bo, realsize = "<", sizes[first_le]
    elif first_be in sizes:
        bo, realsize = ">", sizes[first_be]
    else:
        raise _fail(p, f"not a StarCrash dump (first record length {first_le}, "
                       f"expected {_header_payload(4)} or {_header_payload(8)})")
    hdt = _header_dtype(bo, realsize)
    if size < hdt.itemsize:
        raise _fail(p, f"truncated: header record needs {hdt.itemsize} bytes, found {size}")
    hdr = np.frombuffer(data, dtype=hdt, count=1)[0]
    if int(hdr["m2"]) != int(hdr["m1"]):
        raise _fail(p, f"record 1: bad record marker (closing marker {int(hdr['m2'])}, "
                       f"expected {int(hdr['m1'])})")
    n = int(hdr["n"])
    nleft = int(hdr["nleft"])
    if n < 1:
        raise _fail(p, f"header N={n} must be >= 1")
    if not 0 <= nleft <= n:
        raise _fail(p, f"header NLEFT={nleft} outside 0..N={n}")
    expected = dump_nbytes(n, realsize)
    if size < expected:
        raise _fail(p, f"truncated: expected {expected} bytes for N={n}, found {size}")
    if size > expected and not _is_physics_record(data[expected:], bo):
        raise _fail(p, f"trailing data: expected {expected} bytes for N={n}, found {size}")
    if verify:
        verify_checksum(p, data)  # where starcrash.x checks it: before the records are read

    pdt = _particle_dtype(bo, realsize)
    recs = np.frombuffer(data, dtype=pdt, count=n, offset=hdt.itemsize)
    plen = _particle_payload(realsize)
    bad = (recs["m1"] != plen) | (recs["m2"] != plen)
    if bad.any():
        k = int(np.argmax(bad))
        # the words of starcrash.x (fortran/dump_io.f90), so that both entry points agree
        raise _fail(p, f"record {k + 2}: bad record marker (particle {k + 1})")
    tdt = _trailer_dtype(bo)
    trl = np.frombuffer(data, dtype=tdt, count=1, offset=hdt.itemsize + n * pdt.itemsize)[0]
    if int(trl["m1"]) != 8 or int(trl["m2"]) != 8:
        raise _fail(p, f"record {n + 2}: bad record marker (the (N, NLEFT) trailer)")
    if int(trl["n"]) != n:
        raise _fail(p, f"trailer N={int(trl['n'])} disagrees with header N={n}")
    if int(trl["nleft"]) != nleft:
        raise _fail(p, f"trailer NLEFT={int(trl['nleft'])} disagrees with header NLEFT={nleft}")

    kwargs: dict = {}
    for name, kind in HEADER_FIELDS:
        if kind == "i":
            kwargs[name] = int(hdr[name])
        elif kind == "r":
            kwargs[name] = float(hdr[name])
        else:
            kwargs[name] = np.array(hdr[name], dtype=np.float64)
    table = recs["v"]
    for j, name in enumerate(PARTICLE_FIELDS):
        kwargs[name] = table[:, j].astype(np.float64)
    if size > expected:
        kwargs.update(_parse_physics_record(p, data[expected:], bo, realsize, n))
    return Dump(**kwargs, realsize=realsize, byteorder=bo)


def _is_physics_record(extra: bytes, bo: str) -> bool:
    """The bytes after the trailer frame one record that starts with :data:`PHYSICS_MAGIC`."""
    if len(extra) < 4 + 8:
        return False
    plen = int.from_bytes(extra[:4], "little" if bo == "<" else "big", signed=True)
    return plen + 8 == len(extra) and extra[4:12] in (PHYSICS_MAGIC, PHYSICS_MAGIC_PTMASS)


def _parse_physics_record(p: str, extra: bytes, bo: str, realsize: int, n: int) -> dict:
    """The fields of the physics record (see :class:`Dump`), checked as starcrash.x does."""
    order = "little" if bo == "<" else "big"
    plen = int.from_bytes(extra[:4], order, signed=True)
    if int.from_bytes(extra[plen + 4:plen + 8], order, signed=True) != plen:
        raise _fail(p, f"record {n + 3}: bad record marker (the physics record)")
    nint = 3 if extra[4:12] == PHYSICS_MAGIC_PTMASS else 2
    ints = [int.from_bytes(extra[12 + 4 * k:16 + 4 * k], order, signed=True) for k in range(nint)]
    neos, nintvar = ints[0], ints[1]
    nptm = ints[2] if nint == 3 else 0
    first = 12 + 4 * nint
    nv = (plen + 4 - first) // realsize
    expect = 2 + (n if neos == 1 else 0) + _PTMASS_FIELDS * max(nptm, 0)
    if (neos not in (0, 1) or nintvar not in (1, 2) or nptm < 0
            or nv * realsize + first - 4 != plen or nv != expect):
        raise _fail(p, f"record {n + 3}: bad physics record (NEOS={neos}, NINTVAR={nintvar}, "
                       f"NPTMASS={nptm}, {nv} values for N={n})")
    vals = np.frombuffer(extra, dtype=f"{bo}f{realsize}", count=nv,
                         offset=first).astype(np.float64)
    if not (np.all(np.isfinite(vals[:2])) and np.all(vals[:2] > 0)):
        raise _fail(p, f"physics record: MUNIT={vals[0]!r} RUNIT={vals[1]!r} must be finite "
                       f"and > 0")
    molweight = vals[2:2 + (n if neos == 1 else 0)].copy()
    bad = ~(np.isfinite(molweight) & (molweight > 0))
    if bad.any():
        k = int(np.argmax(bad))
        raise _fail(p, f"particle {k + 1}: MOLWEIGHT={float(molweight[k])!r} must be finite "
                       f"and > 0")
    ptm = vals[2 + molweight.size:].reshape(nptm, _PTMASS_FIELDS)
    if not np.all(np.isfinite(ptm)):
        raise _fail(p, "physics record: a point mass value is not finite")
    return dict(neos=neos, nintvar=nintvar, munit=float(vals[0]), runit=float(vals[1]),
                molweight=molweight, ptmass=ptm[:, :8].copy(), ptmass_acc=ptm[:, 8:].copy())


def _physics_record_bytes(p: str, dump: Dump, realsize: int, bo: str) -> bytes:
    """The physics record of ``dump`` (empty for a dump without one)."""
    if not dump.has_physics_record:
        return b""
    vals = [float(dump.munit), float(dump.runit)]
    mw = np.asarray(dump.molweight, dtype=np.float64)
    if dump.neos == 1:
        if mw.shape != (int(dump.n),):
            raise ValueError(f"{p}: molweight has shape {mw.shape}, expected ({dump.n},)")
    else:
        mw = _empty_array()
    ptm = np.asarray(dump.ptmass, dtype=np.float64).reshape(-1, 8)
    acc = np.asarray(dump.ptmass_acc, dtype=np.float64).reshape(-1, 3)
    if len(acc) != len(ptm):
        acc = np.zeros((len(ptm), 3))
    ints = [dump.neos, dump.nintvar] + ([len(ptm)] if len(ptm) else [])
    magic = PHYSICS_MAGIC_PTMASS if len(ptm) else PHYSICS_MAGIC
    reals = np.concatenate([np.array(vals), mw, np.hstack([ptm, acc]).ravel()])
    payload = (magic + np.array(ints, dtype=f"{bo}i4").tobytes()
               + reals.astype(f"{bo}f{realsize}").tobytes())
    mark = np.array([len(payload)], dtype=f"{bo}i4").tobytes()
    return mark + payload + mark


def _dump_bytes(path: PathLike, dump: Dump, realsize: int, byteorder: str) -> bytes:
    p = os.fspath(path)
    if realsize not in (4, 8):
        raise ValueError(f"{p}: realsize={realsize} must be 4 or 8")
    if byteorder not in ("<", ">", "=", "native"):
        raise ValueError(f"{p}: byteorder={byteorder!r} must be '<' or '>'")
    bo = byteorder
    if bo in ("=", "native"):
        bo = "<" if np.little_endian else ">"
    n = int(dump.n)
    if n < 1:
        raise ValueError(f"{p}: dump N={n} must be >= 1")
    if not 0 <= int(dump.nleft) <= n:
        raise ValueError(f"{p}: dump NLEFT={dump.nleft} outside 0..N={n}")
    for name in PARTICLE_FIELDS:
        arr = np.asarray(getattr(dump, name))
        if arr.shape != (n,):
            raise ValueError(f"{p}: particle array {name} has shape {arr.shape}, expected ({n},)")
    q2 = np.asarray(dump.q2, dtype=np.float64)
    if q2.shape != (6,):
        raise ValueError(f"{p}: q2 has shape {q2.shape}, expected (6,)")

    hdt = _header_dtype(bo, realsize)
    hdr = np.zeros(1, dtype=hdt)
    hdr["m1"] = hdr["m2"] = _header_payload(realsize)
    for name, kind in HEADER_FIELDS:
        value = q2 if kind == "r6" else getattr(dump, name)
        if kind == "i":
            iv = int(value)
            if not -2**31 <= iv < 2**31:
                raise ValueError(f"{p}: header {name.upper()}={iv} does not fit an int32")
            hdr[name] = iv
        else:
            hdr[name] = value
    pdt = _particle_dtype(bo, realsize)
    recs = np.empty(n, dtype=pdt)
    recs["m1"] = recs["m2"] = _particle_payload(realsize)
    table = recs["v"]
    for j, name in enumerate(PARTICLE_FIELDS):
        table[:, j] = getattr(dump, name)
    trl = np.zeros(1, dtype=_trailer_dtype(bo))
    trl["m1"] = trl["m2"] = 8
    trl["n"] = n
    trl["nleft"] = int(dump.nleft)
    return (hdr.tobytes() + recs.tobytes() + trl.tobytes()
            + _physics_record_bytes(p, dump, realsize, bo))


def write_dump(path: PathLike, dump: Dump, realsize: int | None = None,
               byteorder: str | None = None, checksum: bool = True) -> None:
    """Write ``dump`` to ``path`` in the layout of spec §10.4, atomically.

    ``realsize`` (4: legacy float32, 8: float64) and ``byteorder`` ('<', '>' or '=' for native)
    default to ``dump.realsize`` and ``dump.byteorder``. Values are rounded to the REAL size of
    the file; reading a file and writing it back with the same layout reproduces it bit for bit.
    ``checksum``: also write ``<path>.sha256`` (:func:`commit_with_checksum`, as the core does);
    False writes the dump alone, as the original did (a checksum file already beside it is
    then removed, since it would no longer match).
    Raises ``ValueError`` when the arrays do not match ``dump.n``.
    """
    rs = int(dump.realsize if realsize is None else realsize)
    bo = dump.byteorder if byteorder is None else byteorder
    data = _dump_bytes(path, dump, rs, bo)
    if checksum:
        commit_with_checksum(path, data)
        return
    atomic_write_bytes(path, data)
    try:
        os.unlink(checksum_path(path))
    except FileNotFoundError:
        pass


_OUT_RE = re.compile(r"^out(\d+)\.sph$")


def iter_dumps(dirpath: PathLike) -> list[Path]:
    """The ``outNNN.sph`` files of a run folder, sorted by their number NNN (not by name)."""
    folder = Path(os.fspath(dirpath))
    found = []
    for entry in folder.iterdir():
        m = _OUT_RE.match(entry.name)
        if m and entry.is_file():
            found.append((int(m.group(1)), entry.name, entry))
    found.sort()
    return [e for _, _, e in found]


@dataclass
class RestartAux:
    """The contents of ``restart.aux`` (written beside restart.sph with DUMPBYTES = 8 and
    artificial viscosity, NGRADH = 1 or NAV = 4; README "Checksums" and fortran/dump_io.f90)."""

    n: int                  #: particle count of the restart.sph it belongs to
    nit: int                #: its iteration number
    t: float                #: its time [code time], bit-identical to the dump's
    dt: float | None        #: the last step (SCAUX002 only)
    uijmax: np.ndarray      #: the AV's largest mu_ij of each particle (TSTEP, NAV = 1, 2, 4)
    divv: np.ndarray        #: div v of each particle (NAV = 3) [1/time]
    alpha: np.ndarray | None   #: the Cullen-Dehnen alpha_i (NAV = 4)
    hprev: np.ndarray | None   #: h of the solve before the last (NGRADH = 1) [length]
    #: the memory order (PARTICLEORDER = 1): order[i] is the particle number (1-based) that the
    #: run held in memory slot i (the dump itself is in particle-number order)
    order: np.ndarray | None = None


def read_restart_aux(path: PathLike) -> RestartAux:
    """Read a ``restart.aux`` (native byte order, 8-byte values): magic 'SCAUX001' or
    'SCAUX002', N, NIT (int64), T, [DT (float64), FLAGS (int64)], UIJMAX(N), DIVV(N), then for
    SCAUX002 ALPHA_i(N) if FLAGS has 1, HPREV(N) if it has 2 and the memory order (N int64) if
    it has 4. Raises :class:`DumpError` naming the file when it is not such a file."""
    p = os.fspath(path)
    try:
        data = Path(p).read_bytes()
    except OSError as exc:
        raise _fail(p, f"cannot read: {exc.strerror or exc}") from None
    magic = data[:8]
    if magic not in (b"SCAUX001", b"SCAUX002"):
        raise _fail(p, f"not a restart.aux (magic {magic!r})")
    if len(data) < 32:
        raise _fail(p, "truncated header")
    n, nit = (int(v) for v in np.frombuffer(data, "=i8", 2, 8))
    t = float(np.frombuffer(data, "=f8", 1, 24)[0])
    dt, flags, off = None, 0, 32
    if magic == b"SCAUX002":
        if len(data) < 48:
            raise _fail(p, "truncated header")
        dt = float(np.frombuffer(data, "=f8", 1, 32)[0])
        flags = int(np.frombuffer(data, "=i8", 1, 40)[0])
        off = 48
    nreal = 2 + (flags & 1) + ((flags >> 1) & 1)
    narr = nreal + ((flags >> 2) & 1)
    if n < 0 or len(data) != off + 8 * n * narr:
        raise _fail(p, f"{len(data)} bytes, not the {off + 8 * max(n, 0) * narr} of N = {n}")
    arrays = np.frombuffer(data, "=f8", n * nreal, off).reshape(nreal, n).copy()
    alpha = arrays[2] if flags & 1 else None
    hprev = arrays[2 + (flags & 1)] if flags & 2 else None
    order = (np.frombuffer(data, "=i8", n, off + 8 * n * nreal).copy() if flags & 4 else None)
    return RestartAux(n=n, nit=nit, t=t, dt=dt, uijmax=arrays[0], divv=arrays[1], alpha=alpha,
                      hprev=hprev, order=order)


# ---------------------------------------------------------------------------------------------
# Fortran Ew.d formatting and fixed-column parsing
# ---------------------------------------------------------------------------------------------


def format_e(value: float, width: int = 15, digits: int = 7) -> str:
    """Format ``value`` exactly as gfortran's ``Ew.d`` edit descriptor does.

    The mantissa is ``0.`` followed by ``digits`` digits (correctly rounded from the exact binary
    value), the exponent is ``E+dd`` for |exp| <= 99 and ``+ddd`` (no letter) for 99 < |exp|
    <= 999, and the result is right-justified in ``width`` characters, e.g.
    ``format_e(9.817242, 15, 7) == '  0.9817242E+01'``. Zero gives ``0.0000000E+00`` (with a
    minus sign for -0.0), NaN gives ``NaN`` and infinities ``Infinity`` / ``-Infinity`` (``Inf``
    when the field is narrower than the word), right-justified. A value that does not fit gives
    ``width`` asterisks, as Fortran does.
    """
    v = float(value)
    if math.isnan(v):
        body = "NaN"
    elif math.isinf(v):
        word = "Infinity" if width >= (9 if v < 0 else 8) else "Inf"
        body = ("-" if v < 0 else "") + word
    else:
        neg = math.copysign(1.0, v) < 0
        if v == 0.0:
            mant, exp = "0" * digits, 0
        else:
            s = f"{abs(v):.{digits - 1}e}"       # d.ddddddde+XX, correctly rounded
            m, e = s.split("e")
            mant = m.replace(".", "")
            exp = int(e) + 1                       # 0.d1d2... form
        if abs(exp) <= 99:
            etext = f"E{'-' if exp < 0 else '+'}{abs(exp):02d}"
        elif abs(exp) <= 999:
            etext = f"{'-' if exp < 0 else '+'}{abs(exp):03d}"
        else:
            return "*" * width
        body = ("-" if neg else "") + "0." + mant + etext
        if len(body) > width and body.startswith(("0.", "-0.")):
            # Fortran may drop the optional leading zero when the field is exactly one short.
            body = body.replace("0.", ".", 1)
    if len(body) > width:
        return "*" * width
    return body.rjust(width)


def format_history_line(values: Iterable[float], width: int = 15, digits: int = 7) -> str:
    """One history line: every value with :func:`format_e` and no separator (no newline)."""
    return "".join(format_e(v, width, digits) for v in values)


_FUSED_EXP = re.compile(r"(?<=[0-9.])([+-])(\d+)$")


def _parse_token(tok: str) -> float:
    """Parse one Fortran real: E/D exponents, exponent without letter, NaN, Infinity."""
    s = tok.strip()
    if not s:
        raise ValueError("empty field")
    try:
        return float(s)
    except ValueError:
        pass
    s2 = s.replace("D", "E").replace("d", "E")
    if "E" not in s2.upper():
        s2 = _FUSED_EXP.sub(r"E\1\2", s2)
    return float(s2)


def _split_line(line: str, ncol: int, width: int) -> list[str]:
    """Split a line into ``ncol`` tokens: fixed columns when the length fits, else whitespace."""
    if len(line) == ncol * width:
        return [line[k * width:(k + 1) * width] for k in range(ncol)]
    return line.split()


def _parse_rows(text: str, ncol: int, width: int, source: str, first_line: int = 1
                ) -> np.ndarray:
    """Parse lines of ``ncol`` Fortran reals into an (nrows, ncol) float64 array."""
    lines = text.splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    nrows = len(lines)
    if nrows == 0:
        return np.zeros((0, ncol), dtype=np.float64)
    # Fast path: every line exactly ncol*width characters of standard numbers.
    if all(len(ln) == ncol * width for ln in lines):
        try:
            blob = "".join(lines).encode("ascii")
            arr = np.frombuffer(blob, dtype=f"S{width}").astype(np.float64)
            return arr.reshape(nrows, ncol)
        except (ValueError, UnicodeEncodeError):
            pass  # fall back to the careful parser below, which names the bad line
    out = np.empty((nrows, ncol), dtype=np.float64)
    for i, ln in enumerate(lines):
        lineno = first_line + i
        toks = _split_line(ln, ncol, width)
        if len(toks) != ncol:
            raise HistoryError(f"{source}: line {lineno}: found {len(toks)} values, "
                               f"expected {ncol}")
        for j, tok in enumerate(toks):
            try:
                out[i, j] = _parse_token(tok)
            except ValueError:
                raise HistoryError(f"{source}: line {lineno}, column {j + 1}: cannot read "
                                   f"{tok.strip()!r} as a number") from None
    return out


# ---------------------------------------------------------------------------------------------
# History files (spec §10.2, §10.3, §10.7)
# ---------------------------------------------------------------------------------------------

#: energy.sph (8E15.7): time, E_pot, E_kin, E_int, E_tot, S_tot, J_tot, rho_max.
ENERGY_COLUMNS: tuple[str, ...] = ("t", "epot", "ekin", "eint", "etot", "stot", "jtot",
                                   "rhomax")
#: com.sph (13E15.7): time, COM and COM velocity of star 1 and of star 2 (zeros for one star).
COM_COLUMNS: tuple[str, ...] = ("t", "x1", "y1", "z1", "vx1", "vy1", "vz1",
                                "x2", "y2", "z2", "vx2", "vy2", "vz2")
#: spin.sph (11E15.7): time, J1x, J1y, J1z, J1p, J1m, J2x, J2y, J2z, J2p, J2m.
SPIN_COLUMNS: tuple[str, ...] = ("t", "j1x", "j1y", "j1z", "j1p", "j1m",
                                 "j2x", "j2y", "j2z", "j2p", "j2m")
#: biout.sph (7E14.6): time, r12, alpha_bin, Rmax1, Rmax2, BU1, BU2 (angles in radians).
BIOUT_COLUMNS: tuple[str, ...] = ("t", "r12", "alpha", "rmax1", "rmax2", "bu1", "bu2")
#: gwdata.sph (7E15.7): time, I''xx, I''yy, I''zz, I''xy, I''yz, I''xz (this column order).
GWDATA_COLUMNS: tuple[str, ...] = ("t", "ixx", "iyy", "izz", "ixy", "iyz", "ixz")


def read_history(path: PathLike, columns: Sequence[str], width: int = 15) -> np.recarray:
    """Read an ASCII history file into a record array with one float64 field per column.

    Lines are split into fixed ``width``-character fields when their length is exactly
    ``len(columns) * width`` (so Fortran numbers that touch each other are read correctly),
    otherwise on whitespace. ``NaN``, ``Infinity``, ``D`` exponents and the three-digit exponent
    form without a letter (``0.1234567-100``) are accepted. Blank trailing lines are ignored;
    an empty file gives a zero-length array. Access columns as ``h.t`` or ``h['t']``.
    Raises :class:`HistoryError` naming the file and the line on a malformed line.
    """
    p = os.fspath(path)
    try:
        with open(p, encoding="ascii", errors="replace") as fh:
            text = fh.read()
    except OSError as exc:
        raise HistoryError(f"{p}: cannot read: {exc.strerror or exc}") from None
    rows = _parse_rows(text, len(columns), width, p)
    rec = np.rec.fromarrays([rows[:, j].copy() for j in range(len(columns))],
                            names=list(columns)) if rows.shape[0] else \
        np.recarray((0,), dtype=[(c, np.float64) for c in columns])
    return rec


def read_energy(path: PathLike) -> np.recarray:
    """energy.sph (spec §10.2): fields :data:`ENERGY_COLUMNS` (code units)."""
    return read_history(path, ENERGY_COLUMNS, 15)


def read_com(path: PathLike) -> np.recarray:
    """com.sph (spec §10.2): fields :data:`COM_COLUMNS` (lengths, length/time)."""
    return read_history(path, COM_COLUMNS, 15)


def read_spin(path: PathLike) -> np.recarray:
    """spin.sph (spec §10.2): fields :data:`SPIN_COLUMNS` (angular momenta, mass length^2/time)."""
    return read_history(path, SPIN_COLUMNS, 15)


def read_biout(path: PathLike) -> np.recarray:
    """biout.sph (spec §10.3, E14.6 columns): fields :data:`BIOUT_COLUMNS`."""
    return read_history(path, BIOUT_COLUMNS, 14)


def read_gwdata(path: PathLike) -> np.recarray:
    """gwdata.sph (spec §10.7): fields :data:`GWDATA_COLUMNS` (second derivatives of I)."""
    return read_history(path, GWDATA_COLUMNS, 15)


def _history_rows(data, ncol: int | None) -> np.ndarray:
    if isinstance(data, np.ndarray) and data.dtype.names:
        rows = np.column_stack([np.asarray(data[nm], dtype=np.float64) for nm in data.dtype.names])
    else:
        rows = np.asarray(data, dtype=np.float64)
        if rows.ndim == 1:
            rows = rows.reshape(1, -1) if rows.size else rows.reshape(0, ncol or 0)
    if rows.ndim != 2 or (ncol is not None and rows.shape[1] != ncol and rows.shape[0]):
        raise ValueError(f"history data must be (rows, {ncol}), got shape {rows.shape}")
    return rows


def write_history(path: PathLike, data, width: int = 15, digits: int = 7,
                  ncol: int | None = None) -> None:
    """Write rows of reals in Fortran ``(kEw.d)`` format, one line per row, atomically.

    ``data`` is a 2-D array (rows, columns) or a structured / record array (fields in order).
    The result is what the Fortran program writes, e.g. energy.sph with ``width=15, digits=7``.
    """
    rows = _history_rows(data, ncol)
    text = "".join(format_history_line(r, width, digits) + "\n" for r in rows)
    atomic_write_bytes(path, text.encode("ascii"))


def write_energy(path: PathLike, data) -> None:
    """Write energy.sph (8E15.7) from (rows, 8) data or a record array of ENERGY_COLUMNS."""
    write_history(path, data, 15, 7, len(ENERGY_COLUMNS))


def write_com(path: PathLike, data) -> None:
    """Write com.sph (13E15.7)."""
    write_history(path, data, 15, 7, len(COM_COLUMNS))


def write_spin(path: PathLike, data) -> None:
    """Write spin.sph (11E15.7)."""
    write_history(path, data, 15, 7, len(SPIN_COLUMNS))


def write_biout(path: PathLike, data) -> None:
    """Write biout.sph (7E14.6)."""
    write_history(path, data, 14, 6, len(BIOUT_COLUMNS))


def write_gwdata(path: PathLike, data) -> None:
    """Write gwdata.sph (7E15.7), columns in the order of :data:`GWDATA_COLUMNS`."""
    write_history(path, data, 15, 7, len(GWDATA_COLUMNS))


# ---------------------------------------------------------------------------------------------
# pos.sph (spec §9.11)
# ---------------------------------------------------------------------------------------------

#: Particle columns of pos.sph, in file order.
POS_FIELDS: tuple[str, ...] = ("x", "y", "z", "am", "hp", "rho", "a")


@dataclass
class Pos:
    """A relaxed star as stored in pos.sph / pos2.sph (spec §9.11).

    ``n`` particles, ``nnopt`` target neighbour count, ``hmin`` / ``hmax`` h clamps [length],
    ``gam`` adiabatic index, ``trelax`` the sixth header field (TRELAX by intent; the original
    b2pos wrote YGRLIM there, spec §11 B24). Arrays (float64, length n): positions ``x, y, z``
    [length], masses ``am`` [mass], smoothing lengths ``hp`` [length], density ``rho``
    [mass/length^3] and entropic variable ``a``.
    """

    n: int
    nnopt: int
    hmin: float
    hmax: float
    gam: float
    trelax: float
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    am: np.ndarray
    hp: np.ndarray
    rho: np.ndarray
    a: np.ndarray

    @property
    def pos(self) -> np.ndarray:
        """Positions, shape (n, 3) [length]."""
        return np.column_stack((self.x, self.y, self.z))

    @property
    def total_mass(self) -> float:
        """Sum of the masses [mass]."""
        return float(np.sum(self.am, dtype=np.float64))


def _perr(path: str, msg: str) -> PosError:
    return PosError(f"{path}: {msg}")


def read_pos(path: PathLike) -> Pos:
    """Read pos.sph / pos2.sph (spec §9.11).

    Line 1 is ``(2I6,4E15.7)``: N, NNOPT, HMIN, HMAX, GAM, TRELAX-slot (read by fixed columns
    when the line has the Fortran length, else by whitespace). Then exactly N lines of
    ``(7E15.7)``: x, y, z, m, h, rho, A. Raises :class:`PosError` naming the file when the header
    is unreadable, N < 1, a line is malformed or the number of lines differs from N.
    """
    p = os.fspath(path)
    try:
        with open(p, encoding="ascii", errors="replace") as fh:
            text = fh.read()
    except OSError as exc:
        raise _perr(p, f"cannot read: {exc.strerror or exc}") from None
    head, _, body = text.partition("\n")
    if not head.strip():
        raise _perr(p, "empty file or blank header line (expected N, NNOPT, HMIN, HMAX, GAM, "
                       "TRELAX)")
    if len(head) == 12 + 4 * 15:
        toks = [head[0:6], head[6:12]] + [head[12 + 15 * k:27 + 15 * k] for k in range(4)]
    else:
        toks = head.split()
    if len(toks) != 6:
        raise _perr(p, f"line 1: found {len(toks)} header values, expected 6 (N, NNOPT, HMIN, "
                       "HMAX, GAM, TRELAX)")
    try:
        n = int(toks[0])
        nnopt = int(toks[1])
    except ValueError:
        raise _perr(p, f"line 1: N and NNOPT must be integers, found {toks[0].strip()!r} and "
                       f"{toks[1].strip()!r}") from None
    reals = []
    for name, tok in zip(("HMIN", "HMAX", "GAM", "TRELAX"), toks[2:], strict=False):
        try:
            reals.append(_parse_token(tok))
        except ValueError:
            raise _perr(p, f"line 1: cannot read {name} from {tok.strip()!r}") from None
    if n < 1:
        raise _perr(p, f"header N={n} must be >= 1")
    try:
        rows = _parse_rows(body, len(POS_FIELDS), 15, p, first_line=2)
    except HistoryError as exc:
        raise PosError(str(exc)) from None
    if rows.shape[0] != n:
        raise _perr(p, f"header N={n} but {rows.shape[0]} particle lines follow")
    cols = {name: rows[:, j].copy() for j, name in enumerate(POS_FIELDS)}
    return Pos(n=n, nnopt=nnopt, hmin=reals[0], hmax=reals[1], gam=reals[2], trelax=reals[3],
               **cols)


def _format_i(value: int, width: int) -> str:
    s = str(int(value))
    return "*" * width if len(s) > width else s.rjust(width)


def write_pos(path: PathLike, pos: Pos) -> None:
    """Write ``pos`` as pos.sph (spec §9.11) atomically: ``(2I6,4E15.7)`` then N x ``(7E15.7)``.

    Raises ``ValueError`` if N or NNOPT does not fit the I6 field (the Fortran reader could not
    read it back) or an array length differs from N.
    """
    p = os.fspath(path)
    n = int(pos.n)
    if n < 1:
        raise ValueError(f"{p}: N={n} must be >= 1")
    for name, val in (("N", n), ("NNOPT", int(pos.nnopt))):
        if len(str(val)) > 6:
            raise ValueError(f"{p}: {name}={val} does not fit the I6 field of pos.sph")
    cols = []
    for name in POS_FIELDS:
        arr = np.asarray(getattr(pos, name), dtype=np.float64)
        if arr.shape != (n,):
            raise ValueError(f"{p}: column {name} has shape {arr.shape}, expected ({n},)")
        cols.append(arr)
    head = (_format_i(n, 6) + _format_i(pos.nnopt, 6)
            + format_history_line((pos.hmin, pos.hmax, pos.gam, pos.trelax), 15, 7))
    lines = [head]
    rows = np.column_stack(cols)
    lines.extend(format_history_line(r, 15, 7) for r in rows)
    atomic_write_bytes(p, ("\n".join(lines) + "\n").encode("ascii"))


def pos_physics_path(pos_path: PathLike) -> Path:
    """The physics file beside a pos file: pos.sph -> pos.phys, pos2.sph -> pos2.phys."""
    p = Path(os.fspath(pos_path))
    return p.with_suffix(".phys") if p.suffix == ".sph" else p.with_name(p.name + ".phys")


def write_pos_physics(pos_path: PathLike, dump: Dump) -> Path | None:
    """The physics file of a pos file made from ``dump`` (``starcrash b2pos``), when the dump has
    the physics record: ``SCPOSPHYS01``, then ``NEOS NINTVAR N NPTMASS``, ``MUNIT RUNIT``, the
    point masses as ``m x y z h``, one per line (the dump's frame, as the particles of the pos
    file), and for NEOS = 1 the N mean molecular weights, one per line (read by the relaxed-star
    setups, fortran/setups_binary.f90 read_star_physics: with NINTVAR = 2 the pos file's A
    column is u; hy1 and hyq place the point masses with their star). A stale physics file
    beside ``pos_path`` is removed when the dump has none. Returns the path written, or None."""
    target = pos_physics_path(pos_path)
    if not dump.has_physics_record:
        target.unlink(missing_ok=True)
        return None
    ptm = np.asarray(dump.ptmass, dtype=np.float64).reshape(-1, 8)
    lines = ["SCPOSPHYS01", f"{dump.neos} {dump.nintvar} {dump.n} {len(ptm)}",
             f"{float(dump.munit)!r} {float(dump.runit)!r}"]
    lines.extend(" ".join(repr(float(v)) for v in row[[0, 1, 2, 3, 7]]) for row in ptm)
    if dump.neos == 1:
        lines.extend(repr(float(v)) for v in dump.molweight)
    atomic_write_bytes(target, ("\n".join(lines) + "\n").encode("ascii"))
    return target


def dump_to_pos(dump: Dump) -> Pos:
    """The b2pos conversion (spec §10.9) without its header bug: the sixth field is TRELAX.

    Keeps x, y, z, m, h, rho and A of every particle and N, NNOPT, HMIN, HMAX, GAM, TRELAX.
    """
    return Pos(n=int(dump.n), nnopt=int(dump.nnopt), hmin=float(dump.hmin),
               hmax=float(dump.hmax), gam=float(dump.gam), trelax=float(dump.trelax),
               **{name: np.array(getattr(dump, name), dtype=np.float64)
                  for name in POS_FIELDS})
