"""Initial conditions built from arrays: any test problem set up from Python.

A run is described by per-particle arrays (positions, velocities, masses, smoothing lengths h and
the entropic variable A, so that P = A rho^Gamma; code units with G = 1) and a
:class:`starcrash.inputs.RunInput`. :func:`write_run` turns them into a run folder that
``starcrash.x`` and ``starcrash run`` continue as a restart: ``sph.input`` plus a legacy
``restart.sph`` written by the core after LFSTART (forces at t = 0 and the first half kick,
spec §8.3), exactly as a built-in setup ends. :func:`run_arrays` also runs it.

Helpers for standard initial conditions:

* :func:`uniform_sphere_lattice` -- an FCC (or simple cubic) lattice cut to a sphere;
* :func:`stretch_to_profile` -- radial stretching of a uniform sphere to another density profile
  (equal-mass particles keep their rank in enclosed mass);
* :func:`smoothing_lengths` -- h from the local density, h = (3 NNOPT m / (32 pi rho))^(1/3),
  so that the sphere of radius 2h holds NNOPT particles (the idea of OPTHP2, spec §9.3);
* :func:`sph_density` -- NENE + ADJUST passes and RHOS of the core on given particles, or
  with NGRADH = 1 the core's joint h-density solve of the grad-h formulation;
* :func:`evrard` and :func:`sedov` -- the two shipped test problems (``inputs/evrard``,
  ``inputs/sedov``).

The formulation: the builders take ``ngradh`` and ``nkernel`` (those of the run's sph.input,
default 0 and 0: StarCrash 1.0, the cubic spline). With NGRADH = 1 their h and densities are
the ones the run itself solves for at its start (LFSTART keeps an h that already meets the
constraint, bit for bit), so that quantities set from the density (A from a thermal energy)
hold exactly in the run; NGRADH = 0 gives the same bits as before NGRADH existed.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from . import inputs

__all__ = [
    "SEDOV_XI0_GAMMA53",
    "InitialConditionError",
    "Particles",
    "evrard",
    "run_arrays",
    "sedov",
    "sedov_radius",
    "smoothing_lengths",
    "sph_density",
    "stretch_to_profile",
    "uniform_sphere_lattice",
    "validate_arrays",
    "write_run",
]

#: Sedov-Taylor constant xi0 of R(t) = xi0 (E t^2 / rho)^(1/5) for Gamma = 5/3.
SEDOV_XI0_GAMMA53 = 1.15167

_ARRAY_NAMES = ("x", "y", "z", "vx", "vy", "vz", "m", "h", "A")


class InitialConditionError(ValueError):
    """Bad initial-condition arrays; the message is one line naming the array."""


@dataclasses.dataclass
class Particles:
    """Particle arrays of an initial condition (code units, G = 1), all of length n."""

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    vz: np.ndarray
    m: np.ndarray   #: masses
    h: np.ndarray   #: smoothing lengths (kernel support 2h)
    A: np.ndarray   #: entropic variable, P = A rho^Gamma

    @property
    def n(self) -> int:
        """Number of particles."""
        return len(self.x)

    def arrays(self) -> tuple[np.ndarray, ...]:
        """(x, y, z, vx, vy, vz, m, h, A), the positional arguments of :func:`write_run`."""
        return tuple(getattr(self, k) for k in _ARRAY_NAMES)


# ---------------------------------------------------------------------------------------------
# Checking the arrays
# ---------------------------------------------------------------------------------------------


def validate_arrays(x: Any, y: Any, z: Any, vx: Any, vy: Any, vz: Any, m: Any, h: Any,
                    A: Any) -> tuple[np.ndarray, ...]:
    """Check the nine arrays and return them as contiguous float64 1-D arrays.

    They must be 1-D, of one common length >= 1 and finite, with m > 0, h > 0 and A >= 0.
    Raises :class:`InitialConditionError` with one line naming the first bad array.
    """
    out: list[np.ndarray] = []
    for name, value in zip(_ARRAY_NAMES, (x, y, z, vx, vy, vz, m, h, A), strict=True):
        try:
            arr = np.ascontiguousarray(value, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InitialConditionError(f"initial conditions: array '{name}' is not numeric: "
                                        f"{' '.join(str(exc).split())}") from None
        if arr.ndim != 1:
            raise InitialConditionError(f"initial conditions: array '{name}' must be 1-D, "
                                        f"got shape {arr.shape}")
        out.append(arr)
    n = len(out[0])
    if n < 1:
        raise InitialConditionError("initial conditions: array 'x' is empty (need >= 1 particle)")
    for name, arr in zip(_ARRAY_NAMES, out, strict=True):
        if len(arr) != n:
            raise InitialConditionError(f"initial conditions: array '{name}' has length {len(arr)},"
                                        f" 'x' has {n}")
        bad = ~np.isfinite(arr)
        if bad.any():
            i = int(np.argmax(bad))
            raise InitialConditionError(f"initial conditions: array '{name}' has {int(bad.sum())} "
                                        f"non-finite values (first at index {i}: {arr[i]})")
    for name, arr, strict in (("m", out[6], True), ("h", out[7], True), ("A", out[8], False)):
        bad = arr <= 0 if strict else arr < 0
        if bad.any():
            i = int(np.argmax(bad))
            rule = "> 0" if strict else ">= 0"
            raise InitialConditionError(f"initial conditions: array '{name}' must be {rule}: "
                                        f"{int(bad.sum())} values are not (first at index {i}: "
                                        f"{arr[i]})")
    return tuple(out)


# ---------------------------------------------------------------------------------------------
# Running the core on the arrays
# ---------------------------------------------------------------------------------------------


@contextmanager
def _in_directory(path: Path) -> Iterator[None]:
    old = Path.cwd()
    os.chdir(path)
    try:
        yield
    finally:
        os.chdir(old)


def _text(msg: bytes | str) -> str:
    if isinstance(msg, bytes):
        msg = msg.decode(errors="replace")
    return " ".join(str(msg).split())


def _world(comm: Any | None) -> Any:
    if comm is not None:
        return comm
    from mpi4py import MPI

    return MPI.COMM_WORLD


def write_run(directory: str | os.PathLike[str], x: Any, y: Any, z: Any, vx: Any, vy: Any,
              vz: Any, m: Any, h: Any, A: Any, run: inputs.RunInput, *, comm: Any | None = None,
              quiet: bool = True, dumpbytes: int | None = None) -> Path:
    """Make `directory` a run folder that starts from the given particles; return its restart.sph.

    Writes ``sph.input`` (`run`, with N set to the particle count) and ``restart.sph``: the core
    loads the particles, runs LFSTART (neighbours, densities, forces at t = 0, the time step and
    the first half kick of the leapfrog, spec §8.3) and dumps the state, so ``starcrash.x`` or
    ``starcrash run`` continue it as a restart (T = 0, NIT = 0). Arrays: positions [length],
    velocities [length/time], masses [mass], smoothing lengths h [length] (support 2h) and the
    entropic variable A (P = A rho^Gamma); code units with G = 1.

    comm: mpi4py communicator (default COMM_WORLD; every rank must call with the same arrays).
    dumpbytes: REAL size of this restart.sph (default: run.dumpbytes; 8 keeps the arrays exact).
    Raises :class:`InitialConditionError` for bad arrays, :class:`inputs.InputError` for bad
    parameters and ``RuntimeError`` if the core fails; nothing is written in those cases.
    """
    from . import _core

    arrs = validate_arrays(x, y, z, vx, vy, vz, m, h, A)
    n = len(arrs[0])
    run = dataclasses.replace(run, n=n)
    inputs.validate(run, "sph.input", need_polytrope=False)
    size = run.dumpbytes if dumpbytes is None else dumpbytes
    if size not in (4, 8):
        raise inputs.InputError(f"write_run: dumpbytes={size} not one of 4,8")
    mpicomm = _world(comm)
    d = Path(directory).resolve()
    if mpicomm.Get_rank() == 0:
        d.mkdir(parents=True, exist_ok=True)
        inputs.write_input(d / "sph.input", run)
    mpicomm.Barrier()
    args = run.as_dict()
    args.update(dumpbytes=size, quiet=1 if quiet else 0)
    with _in_directory(d):
        _core.sc_set_input(**args)
        ierr, msg = _core.sc_check_input("sph.input", 0)
        if ierr != 0:
            raise inputs.InputError(_text(msg))
        _core.sc_load_particles(mpicomm.py2f(), *arrs)
        ierr, msg = _core.sc_write_start_dump(mpicomm.py2f(), "restart.sph")
        _core.sc_finish()
        if ierr != 0:
            raise RuntimeError(_text(msg))
    mpicomm.Barrier()
    return d / "restart.sph"


def run_arrays(directory: str | os.PathLike[str], x: Any, y: Any, z: Any, vx: Any, vy: Any,
               vz: Any, m: Any, h: Any, A: Any, run: inputs.RunInput, *,
               comm: Any | None = None, quiet: bool = True,
               progress: Callable[[int, float, float, float], None] | None = None,
               progress_every: int = 10) -> Any:
    """Build the run folder with :func:`write_run` and run it to TF; return the driver's RunSummary.

    The start dump is written with 8-byte reals, so the run continues from exactly the state
    LFSTART made (later checkpoints use run.dumpbytes). Arguments as for :func:`write_run` and
    :func:`starcrash.driver.run`.
    """
    from . import driver

    write_run(directory, x, y, z, vx, vy, vz, m, h, A, run, comm=comm, quiet=quiet, dumpbytes=8)
    return driver.run(directory, comm, quiet=quiet, progress=progress,
                      progress_every=progress_every)


def sph_density(x: Any, y: Any, z: Any, m: Any, h: Any, nnopt: int, *, passes: int = 10,
                nnmax: int = 200, hmin: float = -1.0, hmax: float = -1.0,
                comm: Any | None = None, ngradh: int = 0,
                nkernel: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Smoothing lengths and SPH densities of the particles, computed by the core.

    NGRADH = 0 (StarCrash 1.0): starting from `h`, `passes` rounds of NENE + ADJUST (spec §3,
    the passes of OPTHP2, §9.3) move every h towards NNOPT neighbours (self included); then
    NENE + RHOS (§4) give the density, with kernel NKERNEL (0 cubic spline, 1 Wendland C6,
    2 Wendland C4 with Dehnen & Aly's correction). NGRADH = 1: h and rho solved together from
    the guess `h` (``_core.sc_nene_rhos``, module gradh: (4 pi/3)(2h)^3 sum_j W(r_ij, h) =
    NNOPT), exactly what a run with these parameters computes at its start; `passes` is not
    used. HMIN and HMAX clamp h in both (<= 0: off). Returns (h, rho) [length,
    mass/length^3]. Raises :class:`inputs.InputError` for parameters a run would refuse (e.g.
    NNOPT at or below the grad-h self count). The core's particle state is replaced.
    """
    from . import _core

    zeros = np.zeros(len(np.asarray(x)))
    arrs = validate_arrays(x, y, z, zeros, zeros, zeros, m, h, zeros)
    n = len(arrs[0])
    run = inputs.RunInput(tf=1.0, gam=5.0 / 3.0, n=n, nnopt=nnopt, nnmax=nnmax, ngr=0,
                          hmin=hmin, hmax=hmax, ngradh=ngradh, nkernel=nkernel)
    inputs.validate(run, "sph_density", need_polytrope=False)
    args = run.as_dict()
    args["quiet"] = 1
    _core.sc_set_input(**args)
    _core.sc_load_particles(_world(comm).py2f(), *arrs)
    if ngradh == 1:
        hp, rho, _, _ = _core.sc_nene_rhos(n)
        return np.array(hp, dtype=np.float64), np.array(rho, dtype=np.float64)
    hp = arrs[7].copy()
    for _ in range(passes):
        _core.sc_nene(n, 1)
        hp = _core.sc_adjust(n)
    _core.sc_nene(n, 1)
    rho, _ = _core.sc_rhos(n)
    return np.array(hp, dtype=np.float64), np.array(rho, dtype=np.float64)


# ---------------------------------------------------------------------------------------------
# Geometry helpers
# ---------------------------------------------------------------------------------------------


def uniform_sphere_lattice(n_target: int, radius: float = 1.0, lattice: str = "fcc") -> np.ndarray:
    """Lattice points strictly inside a sphere, about `n_target` of them; shape (N, 3).

    lattice: 'fcc' (face-centred cubic, 4 points per cube of side a) or 'cubic'. The spacing is
    chosen so that the expected count (4 pi/3) R^3 / (volume per point) equals `n_target`; the
    actual count differs by the surface discreteness (a few per cent at N ~ 10^3). The lattice
    is placed so that the centre of the sphere is a hole (an octahedral site for FCC, a cell
    centre for the cubic lattice): no particle sits at r = 0, and the set is symmetric under
    r -> -r (zero centre of mass, no net momentum from symmetric forces).
    """
    if n_target < 1:
        raise ValueError(f"uniform_sphere_lattice: n_target={n_target} must be >= 1")
    if not radius > 0:
        raise ValueError(f"uniform_sphere_lattice: radius={radius} must be > 0")
    volume = 4.0 * math.pi / 3.0 * radius**3
    if lattice == "fcc":
        a = (4.0 * volume / n_target) ** (1.0 / 3.0)
        basis = np.array([[0.5, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 0.5], [0.5, 0.5, 0.5]])
    elif lattice == "cubic":
        a = (volume / n_target) ** (1.0 / 3.0)
        basis = np.array([[0.5, 0.5, 0.5]])
    else:
        raise ValueError(f"uniform_sphere_lattice: lattice={lattice!r} not one of 'fcc', 'cubic'")
    k = int(math.ceil(radius / a)) + 1
    idx = np.arange(-k, k + 1, dtype=np.float64)
    cells = np.stack(np.meshgrid(idx, idx, idx, indexing="ij"), axis=-1).reshape(-1, 3)
    pts = (cells[:, None, :] + basis[None, :, :]).reshape(-1, 3) * a
    r2 = np.sum(pts * pts, axis=1)
    pts = pts[r2 < radius * radius]
    # a reproducible order: by radius, then by coordinates
    order = np.lexsort((pts[:, 2], pts[:, 1], pts[:, 0], np.round(np.sum(pts * pts, axis=1), 12)))
    return np.ascontiguousarray(pts[order])


def stretch_to_profile(pos: np.ndarray, radius: float = 1.0, exponent: float | None = None,
                       mass_fraction: Callable[[np.ndarray], np.ndarray] | None = None,
                       ) -> np.ndarray:
    """Move the points of a uniform sphere radially so that equal masses follow another profile.

    A point at r_old keeps its enclosed-mass fraction q = (r_old/R)^3 and moves to r_new with
    M(r_new)/M = q. Give either `exponent` p for rho ∝ r^p (p > -3): r_new = R q^(1/(3+p));
    p = -1 is Evrard's rho = M/(2 pi R^2 r), where M(r) ∝ r^2 and r_new = R (r_old/R)^(3/2);
    or `mass_fraction`, a callable giving M(r)/M for r in [0, R] (increasing, 0 at 0 and 1 at
    R), inverted numerically. Returns the new positions, shape (N, 3).
    """
    p = np.asarray(pos, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"stretch_to_profile: pos must have shape (N, 3), got {p.shape}")
    if (exponent is None) == (mass_fraction is None):
        raise ValueError("stretch_to_profile: give exactly one of exponent, mass_fraction")
    r_old = np.sqrt(np.sum(p * p, axis=1))
    if np.any(r_old >= radius):
        raise ValueError(f"stretch_to_profile: points must lie inside radius={radius}")
    q = (r_old / radius) ** 3
    if exponent is not None:
        if not exponent > -3:
            raise ValueError(f"stretch_to_profile: exponent={exponent} must be > -3")
        r_new = radius * q ** (1.0 / (3.0 + exponent))
    else:
        grid = np.linspace(0.0, radius, 20001)
        frac = np.asarray(mass_fraction(grid), dtype=np.float64)  # type: ignore[misc]
        if np.any(np.diff(frac) < 0) or abs(frac[0]) > 1e-12 or abs(frac[-1] - 1) > 1e-9:
            raise ValueError("stretch_to_profile: mass_fraction must increase from 0 at r=0 "
                             "to 1 at r=radius")
        r_new = np.interp(q, frac, grid)
    scale = np.divide(r_new, r_old, out=np.ones_like(r_old), where=r_old > 0)
    return p * scale[:, None]


def smoothing_lengths(m: Any, rho: Any, nnopt: int) -> np.ndarray:
    """h = (3 NNOPT m / (32 pi rho))^(1/3): the sphere of radius 2h around a particle of mass m
    in density rho holds NNOPT particles of that mass (self included; OPTHP2 idea, spec §9.3)."""
    mm = np.asarray(m, dtype=np.float64)
    rr = np.asarray(rho, dtype=np.float64)
    if nnopt < 1:
        raise ValueError(f"smoothing_lengths: nnopt={nnopt} must be >= 1")
    if np.any(~(mm > 0)) or np.any(~(rr > 0)):
        raise ValueError("smoothing_lengths: m and rho must be > 0")
    return (3.0 * nnopt * mm / (32.0 * math.pi * rr)) ** (1.0 / 3.0)


# ---------------------------------------------------------------------------------------------
# The shipped test problems
# ---------------------------------------------------------------------------------------------


def evrard(n_target: int, nnopt: int = 48, gam: float = 5.0 / 3.0, u0: float = 0.05,
           mass: float = 1.0, radius: float = 1.0, comm: Any | None = None, *, ngradh: int = 0,
           nkernel: int = 0) -> Particles:
    """Evrard (1988) collapse: a cold gas sphere with rho = M / (2 pi R^2 r) inside R, at rest.

    Equal-mass particles on an FCC lattice stretched radially (r_new = R (r_old/R)^(3/2)).
    h starts from the analytic density and is refined by :func:`sph_density` with the run's
    formulation (`ngradh`, `nkernel`: NGRADH = 0, 10 NENE + ADJUST passes to NNOPT neighbours;
    NGRADH = 1, the grad-h solve of the run's start); A = (Gamma - 1) u0 / rho^(Gamma - 1)
    with that SPH density, so that the initial thermal energy is exactly u0 per unit mass
    (U = u0 M) in the run. Code units: G = 1.
    """
    pos = stretch_to_profile(uniform_sphere_lattice(n_target, radius), radius, exponent=-1.0)
    n = len(pos)
    m = np.full(n, mass / n)
    r = np.sqrt(np.sum(pos * pos, axis=1))
    rho_exact = mass / (2.0 * math.pi * radius**2 * r)
    h0 = smoothing_lengths(m, rho_exact, nnopt)
    h, rho = sph_density(pos[:, 0], pos[:, 1], pos[:, 2], m, h0, nnopt, comm=comm,
                         ngradh=ngradh, nkernel=nkernel)
    a = (gam - 1.0) * u0 / rho ** (gam - 1.0)
    zero = np.zeros(n)
    return Particles(pos[:, 0].copy(), pos[:, 1].copy(), pos[:, 2].copy(), zero, zero.copy(),
                     zero.copy(), m, h, a)


def sedov(n_target: int, nnopt: int = 48, gam: float = 5.0 / 3.0, energy: float = 1.0,
          rho0: float = 1.0, radius: float = 1.0, u_cold: float = 1.0e-6,
          comm: Any | None = None, *, ngradh: int = 0, nkernel: int = 0) -> Particles:
    """Sedov-Taylor blast: a cold uniform sphere (density rho0, radius R, u_cold per unit mass)
    at rest, with the energy E put into the particles near the centre.

    Equal-mass particles on an FCC lattice; h and rho from :func:`sph_density` with the run's
    formulation (`ngradh`, `nkernel`: NGRADH = 0, 10 NENE + ADJUST passes to NNOPT
    neighbours; NGRADH = 1, the grad-h solve the run starts with). E is spread over the
    particles within 2 h_c of the centre (h_c: the h of the innermost particle) with weights
    W(r_i, h_c) of the cubic-spline kernel (whatever NKERNEL: the weights only place E),
    u_i = u_cold + E w_i / sum_j m_j w_j; A = (Gamma - 1) u / rho^(Gamma - 1) with that SPH
    density, so that the thermal energy of the run is exactly sum m u_cold + E [energy]. No
    gravity is intended (NGR = 0).
    """
    pos = uniform_sphere_lattice(n_target, radius)
    n = len(pos)
    m = np.full(n, rho0 * 4.0 * math.pi / 3.0 * radius**3 / n)
    h0 = smoothing_lengths(m, np.full(n, rho0), nnopt)
    h, rho = sph_density(pos[:, 0], pos[:, 1], pos[:, 2], m, h0, nnopt, comm=comm,
                         ngradh=ngradh, nkernel=nkernel)
    r = np.sqrt(np.sum(pos * pos, axis=1))
    hc = float(h[np.argmin(r)])
    u = np.full(n, u_cold)
    q = r / hc
    w = np.where(q < 1, 1 - 1.5 * q**2 + 0.75 * q**3, np.where(q < 2, 0.25 * (2 - q) ** 3, 0.0))
    u += energy * w / np.sum(m * w)
    a = (gam - 1.0) * u / rho ** (gam - 1.0)
    zero = np.zeros(n)
    return Particles(pos[:, 0].copy(), pos[:, 1].copy(), pos[:, 2].copy(), zero, zero.copy(),
                     zero.copy(), m, h, a)


def sedov_radius(t: float | np.ndarray, energy: float = 1.0, rho0: float = 1.0,
                 xi0: float = SEDOV_XI0_GAMMA53) -> float | np.ndarray:
    """Shock radius of the Sedov-Taylor blast, R(t) = xi0 (E t^2 / rho0)^(1/5) [length]."""
    return xi0 * (energy * np.asarray(t, dtype=np.float64) ** 2 / rho0) ** 0.2
