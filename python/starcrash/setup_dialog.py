"""``starcrash init``: write the input files of a new run (the job of the original ``testinput``).

Spec §10.10 describes the interactive generator of StarCrash 1.0; this module does the same
job from options or from a short dialogue, with sensible defaults, and refuses unknown or
contradictory choices with the reason (:class:`SetupError`, a ``ValueError``):

* :data:`SETUPS` -- the twelve setups (INAME) and what each needs (stars, files, forced NRELAX).
* :func:`build_setup` -- a validated :class:`starcrash.inputs.RunInput` (+ axes) for one setup
  from a dict of choices; missing choices get defaults.
* :func:`star_layout` -- the centres and extents of the stars a setup will build (used here for
  the default gravity box and by ``starcrash run`` to check that the box covers the stars).
* :func:`ask` -- the interactive dialogue (asks only what the chosen setup needs).
* :func:`write_setup` -- write sph.input, sph.init, axes1.sph / axes2.sph (and copy pos.sph /
  pos2.sph) into a folder.

Defaults (code units, G = 1): GAM = 2, AMNS = RNS = 1, N = 16000 for the lattice setups (about
0.49 N particles per star, spec §9.6) and 8000 for the Monte Carlo ones; NNOPT from the
particle count (32 at 10^3 particles, 48 at 10^4, 72 at 10^5, at most NNMAX/2); the dynamical
time t_dyn = sqrt(RNS^3/AMNS) (rounded to two digits); TRELAX = t_dyn; TF = 10 t_dyn for
relaxations and 20 t_dyn for dynamical runs; DTOUT = TF/10; relaxation over the whole run
(TRELOFF = TF + 0.05, as testinput's "relax the whole run"); NGR = 1 with a box covering the
stars with margin (a cube of +-1.5 R for a single star; for binaries x, y out to the far edge
of the binary + 0.2 R and z +-1.3 R, the boxes of the reference runs), NGR = 2 (particle
extent) for hyperbolic encounters; HMAX = RNS; no artificial viscosity while relaxing, AV
with ALPHA = 0.5, BETA = 1, ETA2 = 0.01 when there is a dynamical phase.

The formulation (README "Setups", "starcrash init"): a new run gets the modern one by default,
:data:`MODERN` -- variational grad-h SPH (NGRADH = 1; Gaburov et al. 2010, Price 2012), the
Wendland C4 kernel (NKERNEL = 2, StarSmasher's default, free of the pairing instability;
Dehnen & Aly 2012) with NNOPT = 100 (at most NNMAX/2 and a quarter of a star's particles) and
NNMAX = 300, and the Cullen & Dehnen (2010) switch (NAV = 4, ALPHA its maximum) where there
is a dynamical phase.
The choice ``legacy`` (``starcrash init --legacy``) writes StarCrash 1.0's, :data:`LEGACY`:
NGRADH = 0, the cubic spline, NNOPT from the particle count (:func:`default_nnopt`), NNMAX =
200 and Monaghan AV (NAV = 2), exactly the files ``starcrash init`` wrote before issue 18
(tests/init_legacy). Relaxed setups take NNOPT from pos.sph either way.
"""

from __future__ import annotations

import math
import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Union

import numpy as np

from . import inputs, variables
from . import io as scio

PathLike = Union[str, "os.PathLike[str]"]

__all__ = [
    "CHOICES",
    "LEGACY",
    "MODERN",
    "SETUPS",
    "AV_DEFAULTS",
    "Formulation",
    "SetupError",
    "SetupKind",
    "StarBox",
    "SetupResult",
    "ask",
    "build_setup",
    "default_nnopt",
    "default_nnopt_wendland",
    "expected_particles",
    "read_axes",
    "secondary_radius",
    "star_layout",
    "summary",
    "write_axes",
    "write_setup",
]


class SetupError(ValueError):
    """An unknown or contradictory choice; the message is one line with the reason."""


@dataclass(frozen=True)
class SetupKind:
    """What one INAME builds (spec §9.5-§9.10, §10.10)."""

    iname: str
    description: str
    stars: int                 #: 1 or 2
    unequal: bool              #: q = QDAR < 1 (2q*, 2iq, hyq)
    method: str                #: 'lattice', 'montecarlo' or 'relaxed' (from pos.sph)
    motion: str                #: 'single', 'corotating', 'irrotational' or 'hyperbolic'

    @property
    def needs_pos(self) -> bool:
        """Reads the relaxed star 1 from pos.sph."""
        return self.method == "relaxed"

    @property
    def needs_pos2(self) -> bool:
        """Reads the relaxed star 2 from pos2.sph."""
        return self.method == "relaxed" and self.unequal

    @property
    def axes_files(self) -> tuple[str, ...]:
        """axes1.sph (and axes2.sph) of the irrotational setups."""
        if self.motion != "irrotational":
            return ()
        return ("axes1.sph", "axes2.sph") if self.unequal else ("axes1.sph",)

    @property
    def forced_nrelax(self) -> int | None:
        """NRELAX the setup needs: 2 for corotating binaries, 0 for irrotational and
        hyperbolic runs (spec §10.10, §11 B27), None (0 or 1) for single stars."""
        return {"corotating": 2, "irrotational": 0, "hyperbolic": 0}.get(self.motion)


SETUPS: dict[str, SetupKind] = {k.iname: k for k in (
    SetupKind("1es", "single star, particles on a lattice with varying masses", 1, False,
              "lattice", "single"),
    SetupKind("1em", "single star, equal-mass particles placed by Monte Carlo", 1, False,
              "montecarlo", "single"),
    SetupKind("2cs", "corotating equal-mass binary, lattice stars", 2, False, "lattice",
              "corotating"),
    SetupKind("2cm", "corotating equal-mass binary, Monte Carlo stars", 2, False, "montecarlo",
              "corotating"),
    SetupKind("2cr", "corotating equal-mass binary of the relaxed star in pos.sph", 2, False,
              "relaxed", "corotating"),
    SetupKind("2qs", "corotating binary with mass ratio QDAR, lattice stars", 2, True,
              "lattice", "corotating"),
    SetupKind("2qm", "corotating binary with mass ratio QDAR, Monte Carlo stars", 2, True,
              "montecarlo", "corotating"),
    SetupKind("2qr", "corotating binary of the relaxed stars in pos.sph and pos2.sph", 2, True,
              "relaxed", "corotating"),
    SetupKind("2i1", "irrotational equal-mass binary of the relaxed star in pos.sph", 2, False,
              "relaxed", "irrotational"),
    SetupKind("2iq", "irrotational binary of the relaxed stars in pos.sph and pos2.sph", 2,
              True, "relaxed", "irrotational"),
    SetupKind("hy1", "hyperbolic encounter of two copies of the relaxed star in pos.sph", 2,
              False, "relaxed", "hyperbolic"),
    SetupKind("hyq", "hyperbolic encounter of the relaxed stars in pos.sph and pos2.sph", 2,
              True, "relaxed", "hyperbolic"),
)}


# ---------------------------------------------------------------------------------------------
# Geometry of the stars a setup builds
# ---------------------------------------------------------------------------------------------


@dataclass
class StarBox:
    """Axis-aligned extent of one star as the setup places it: lo[3], hi[3] [length]."""

    name: str
    lo: np.ndarray
    hi: np.ndarray


def read_axes(path: PathLike) -> tuple[float, float, float]:
    """Read axes1.sph / axes2.sph (spec §9.9, format 3E15.7): three axis ratios > 0."""
    p = os.fspath(path)
    try:
        text = open(p, encoding="ascii", errors="replace").read()
    except OSError as exc:
        raise SetupError(f"{p}: cannot read: {exc.strerror or exc}") from None
    toks = text.split()
    if len(toks) < 3:
        raise SetupError(f"{p}: expected three axis ratios (a1 a2 a3), found {len(toks)} values")
    try:
        vals = tuple(float(t.replace("D", "E").replace("d", "e")) for t in toks[:3])
    except ValueError:
        raise SetupError(f"{p}: cannot read the axis ratios from {' '.join(toks[:3])!r}") from None
    if not all(math.isfinite(v) and v > 0 for v in vals):
        raise SetupError(f"{p}: axis ratios {vals} must be finite and > 0")
    return vals  # type: ignore[return-value]


def write_axes(path: PathLike, axes: tuple[float, float, float]) -> None:
    """Write axes1.sph / axes2.sph in the format (3E15.7) of testinput (spec §10.10)."""
    scio.atomic_write_bytes(path, (scio.format_history_line(axes, 15, 7) + "\n").encode("ascii"))


def _pos_extent(pos: scio.Pos, shift: np.ndarray, scale: np.ndarray | None = None,
                recentre: bool = False) -> tuple[np.ndarray, np.ndarray]:
    p = pos.pos
    if recentre:
        p = p - (p * pos.am[:, None]).sum(axis=0) / pos.am.sum()
    if scale is not None:
        p = p * scale[None, :]
    p = p + shift[None, :]
    return p.min(axis=0), p.max(axis=0)


def secondary_radius(run: inputs.RunInput) -> float:
    """R2 = RNS q^((GAM-2)/(3 GAM-4)), the polytropic mass-radius relation for equal K (§9.8)."""
    return run.rns * run.qdar ** ((run.gam - 2.0) / (3.0 * run.gam - 4.0))


def star_layout(kind: SetupKind | str, run: inputs.RunInput, pos: scio.Pos | None = None,
                pos2: scio.Pos | None = None, axes1: tuple[float, float, float] | None = None,
                axes2: tuple[float, float, float] | None = None) -> list[StarBox]:
    """Where the setup puts its stars (spec §9.5-§9.10; the sane §11 B12 placement for 2qr).

    Polytrope setups use AMNS, RNS (and R2 for q < 1); the 'relaxed' setups use the particles
    of pos.sph / pos2.sph (needed then). Binaries lie on the x axis, except the hyperbolic ones
    on the box diagonal.
    """
    k = SETUPS[kind] if isinstance(kind, str) else kind
    one = np.ones(3)
    q = run.qdar
    if k.motion == "single":
        return [StarBox("star", -run.rns * one, run.rns * one)]
    if k.motion == "hyperbolic":
        if pos is None or (k.unequal and pos2 is None):
            raise SetupError(f"INAME '{k.iname}' needs pos.sph"
                             f"{' and pos2.sph' if k.unequal else ''}")
        if k.unequal:
            qf = pos2.total_mass / pos.total_mass
            rd = run.sep0 / math.sqrt(3.0)
            s1, s2 = -rd * qf / (1 + qf) * one, rd / (1 + qf) * one
            b1, b2 = pos, pos2
        else:
            rd = run.sep0 / math.sqrt(12.0)
            s1, s2 = -rd * one, rd * one
            b1 = b2 = pos
        return [StarBox("star 1", *_pos_extent(b1, s1)), StarBox("star 2", *_pos_extent(b2, s2))]
    # binaries on the x axis
    if k.unequal:
        c1, c2 = -q * run.sep0 / (1 + q), run.sep0 / (1 + q)
    else:
        c1, c2 = -run.sep0 / 2, run.sep0 / 2
    if k.motion == "irrotational" and not k.unequal:
        c1, c2 = run.sep0 / 2, -run.sep0 / 2   # 2i1 puts star 1 at +x (§9.9, B27)
    ex = np.array([1.0, 0.0, 0.0])
    if k.method != "relaxed":
        r2 = secondary_radius(run) if k.unequal else run.rns
        return [StarBox("star 1", c1 * ex - run.rns * one, c1 * ex + run.rns * one),
                StarBox("star 2", c2 * ex - r2 * one, c2 * ex + r2 * one)]
    if pos is None or (k.unequal and pos2 is None):
        raise SetupError(f"INAME '{k.iname}' needs pos.sph{' and pos2.sph' if k.unequal else ''}")
    second = pos2 if k.unequal else pos
    sc1 = np.asarray(axes1) if k.motion == "irrotational" and axes1 is not None else None
    sc2 = np.asarray(axes2 if k.unequal else axes1) \
        if k.motion == "irrotational" and (axes2 if k.unequal else axes1) is not None else None
    recentre = k.motion == "irrotational"
    return [StarBox("star 1", *_pos_extent(pos, c1 * ex, sc1, recentre)),
            StarBox("star 2", *_pos_extent(second, c2 * ex, sc2, recentre))]


# ---------------------------------------------------------------------------------------------
# Defaults
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Formulation:
    """The defaults of ``starcrash init`` for the formulation of a new run."""

    ngradh: int      #: NGRADH: 0 StarCrash 1.0, 1 variational grad-h SPH
    nkernel: int     #: NKERNEL: 0 cubic spline, 1 Wendland C6, 2 Wendland C4
    nav_dynamical: int  #: NAV of a run with a dynamical phase (none while relaxing)
    nnmax: int       #: NNMAX, the neighbour count above which NENE warns


#: The default of new runs: grad-h SPH, Wendland C4 (NNOPT 100), Cullen-Dehnen switch; NNMAX
#: 300, above the ~2.5 NNOPT neighbours of a lattice start (no warning at NNOPT = 100).
MODERN = Formulation(ngradh=1, nkernel=2, nav_dynamical=4, nnmax=300)
#: ``starcrash init --legacy``: StarCrash 1.0's choices (cubic spline, Monaghan AV).
LEGACY = Formulation(ngradh=0, nkernel=0, nav_dynamical=2, nnmax=200)

#: NAV: the default (ALPHA, BETA, ETA2) of ``starcrash init``; for NAV = 4 ALPHA is the
#: switch's maximum (Monaghan's values).
AV_DEFAULTS: dict[int, tuple[float, float, float]] = {
    0: (0.0, 0.0, 0.0), 1: (1.0, 1.0, 0.01), 2: (0.5, 1.0, 0.01), 3: (0.5, 1.0, 0.01),
    4: (0.5, 1.0, 0.01)}


def default_nnopt_wendland(nparticles: int, nnmax: int = 200) -> int:
    """Target neighbour count with a Wendland kernel: 100 (Dehnen & Aly 2012: C4 at NNOPT ~ 200
    resolves like the spline at ~ 50, and no pairing at any NNOPT), at most NNMAX/2 and a
    quarter of the ``nparticles`` of a star (small test stars)."""
    return int(max(2, min(100, nnmax // 2, nparticles // 4)))


def default_nnopt(nparticles: int, nnmax: int = 200) -> int:
    """Target neighbour count for a star of ``nparticles``: 24 log10(N) - 48 clamped to
    [32, 100] and to at most NNMAX/2 (48 for 10^4 particles, the reference runs)."""
    guess = round(24.0 * math.log10(max(nparticles, 10)) - 48.0)
    return int(max(2, min(max(32, min(100, guess)), nnmax // 2)))


def expected_particles(kind: SetupKind, run: inputs.RunInput) -> tuple[int, int]:
    """Particles of star 1 and star 2 (0 for a single star) the setup will make.

    Lattice: the exact SETUP1ES count from the core when it is built, else 0.49 N (§9.6);
    star 2 of 2qs scales with (R2/RNS)^3. Monte Carlo: N (and INT(QDAR N) for 2qm). Relaxed
    setups: the counts of pos.sph / pos2.sph are not known here (0).
    """
    if kind.method == "relaxed":
        return 0, 0
    if kind.method == "lattice":
        n1 = _lattice_count(run.n, run.gam, run.amns, run.rns)
        n2 = 0
        if kind.stars == 2:
            n2 = n1 if not kind.unequal else int(round(n1 * (secondary_radius(run)
                                                              / run.rns) ** 3))
        return n1, n2
    n2 = 0 if kind.stars == 1 else (int(run.qdar * run.n) if kind.unequal else run.n)
    return run.n, n2


def _lattice_count(n: int, gam: float, amns: float, rns: float) -> int:
    try:
        from . import _core

        count = int(_core.sc_setup1es_count(n, gam, amns, rns))
        if count > 0:
            return count
    except (ImportError, AttributeError):
        pass
    return max(1, int(0.49 * n))


def _round_sig(x: float, digits: int = 3) -> float:
    if x == 0 or not math.isfinite(x):
        return x
    return round(x, -int(math.floor(math.log10(abs(x)))) + digits - 1)


# ---------------------------------------------------------------------------------------------
# Building a setup from choices
# ---------------------------------------------------------------------------------------------

#: Choices accepted by build_setup (lower-case RunInput names plus 'box', 'pos', 'pos2',
#: 'axes1', 'axes2').
CHOICES: tuple[str, ...] = (
    "n", "nnopt", "gam", "amns", "rns", "tf", "dtout", "nrelax", "trelax", "treloff", "sep0",
    "qdar", "rp", "vpeak", "nav", "alpha", "beta", "eta2", "ngr", "box", "hmin", "hmax",
    "ngravrad", "sol", "ngrav", "nnmax", "dumpbytes", "ndensplot", "pos", "pos2", "axes1",
    "axes2", "ngradh", "nkernel", "legacy",
)


@dataclass
class SetupResult:
    """What :func:`write_setup` writes: the parameters, INAME, axes and relaxed-star files."""

    kind: SetupKind
    run: inputs.RunInput
    axes1: tuple[float, float, float] | None = None
    axes2: tuple[float, float, float] | None = None
    pos_path: Path | None = None
    pos2_path: Path | None = None
    pos: scio.Pos | None = None
    pos2: scio.Pos | None = None
    notes: tuple[str, ...] = ()

    @property
    def iname(self) -> str:
        """The setup code written to sph.init."""
        return self.kind.iname


def _opt(flag: str) -> str:
    return "--" + flag.replace("_", "-")


def _refuse(msg: str) -> None:
    raise SetupError(msg)


def _check_allowed(kind: SetupKind, given: dict[str, Any]) -> None:
    """Refuse options that mean nothing for this setup (spec §10.10 asks only what it needs)."""
    code = kind.iname
    single = kind.stars == 1
    for name in ("sep0",):
        if single and name in given:
            _refuse(f"{_opt(name)} is meaningless for the single-star setup '{code}'")
    if "qdar" in given and not kind.unequal:
        _refuse(f"--qdar is only for unequal-mass setups (2qs, 2qm, 2qr, 2iq, hyq), not '{code}'")
    for name in ("rp", "vpeak"):
        if name in given and kind.motion != "hyperbolic":
            _refuse(f"{_opt(name)} is only for the hyperbolic setups (hy1, hyq), not '{code}'")
    if "pos" in given and not kind.needs_pos:
        _refuse(f"--pos is only for setups built from a relaxed star (2cr, 2qr, 2i1, 2iq, hy1, "
                f"hyq), not '{code}'")
    if "pos2" in given and not kind.needs_pos2:
        _refuse(f"--pos2 is only for the unequal-mass relaxed setups (2qr, 2iq, hyq), not '{code}'")
    if "axes1" in given and not kind.axes_files:
        _refuse(f"--axes1 is only for the irrotational setups (2i1, 2iq), not '{code}'")
    if "axes2" in given and "axes2.sph" not in kind.axes_files:
        _refuse(f"--axes2 is only for the unequal-mass irrotational setup 2iq, not '{code}'")
    if kind.method == "relaxed":
        for name in ("n", "amns", "rns"):
            if name in given:
                _refuse(f"{_opt(name)} cannot be chosen for '{code}': the stars come from "
                        f"pos.sph{' / pos2.sph' if kind.unequal else ''}")
    forced = kind.forced_nrelax
    if "nrelax" in given:
        nr = given["nrelax"]
        if forced is not None and nr != forced:
            why = {2: "corotating binaries relax with NRELAX=2",
                   0: "irrotational and hyperbolic runs start dynamical (NRELAX=0)"}[forced]
            _refuse(f"--nrelax {nr} contradicts the setup '{code}': {why}")
        if forced is None and nr not in (0, 1):
            _refuse(f"--nrelax {nr} is not possible for a single star (0 dynamics or 1 drag)")
    if "nrelax" in given and given["nrelax"] == 0 and ("trelax" in given or "treloff" in given):
        _refuse("--trelax/--treloff given with --nrelax 0: there is no relaxation to time")
    if forced == 0 and ("trelax" in given or "treloff" in given):
        _refuse(f"--trelax/--treloff mean nothing for '{code}': it runs without relaxation "
                f"(NRELAX=0)")


def _load_pos(path: PathLike, label: str) -> scio.Pos:
    p = Path(os.fspath(path))
    if not p.exists():
        _refuse(f"{p}: not found; the setup needs {label} (make it from a relaxed dump with "
                f"`starcrash b2pos DUMP -o {label}`)")
    try:
        return scio.read_pos(p)
    except scio.PosError as exc:
        raise SetupError(str(exc)) from None


def _star_radius(pos: scio.Pos) -> float:
    p = pos.pos
    c = (p * pos.am[:, None]).sum(axis=0) / pos.am.sum()
    return float(np.sqrt(((p - c) ** 2).sum(axis=1)).max())


def build_setup(iname: str, choices: dict[str, Any] | None = None,
                folder: PathLike | None = None) -> SetupResult:
    """Turn ``choices`` (option name -> value; absent = default) into a checked setup.

    ``folder`` is where pos.sph / pos2.sph / axes files are looked for when no 'pos' / 'pos2'
    choice names them. Raises :class:`SetupError` for an unknown INAME, an option the setup
    does not use, contradictory values or values the run would refuse (the message says why).
    The formulation is :data:`MODERN` unless the choice ``legacy`` is true (:data:`LEGACY`);
    the choices ``ngradh``, ``nkernel`` and ``nav`` override it.
    """
    code = str(iname).strip().lower()
    if code not in SETUPS:
        raise SetupError(f"unknown setup '{code}' (known: {', '.join(SETUPS)})")
    kind = SETUPS[code]
    given = {k: v for k, v in (choices or {}).items() if v is not None}
    for name in given:
        if name not in CHOICES:
            raise SetupError(f"unknown choice {name!r}")
    _check_allowed(kind, given)
    base = Path(os.fspath(folder)) if folder is not None else Path(".")
    notes: list[str] = []
    form = LEGACY if given.pop("legacy", False) else MODERN
    ngradh = int(given.get("ngradh", form.ngradh))
    nkernel = int(given.get("nkernel", form.nkernel))
    if ngradh not in (0, 1):
        _refuse(f"--ngradh {ngradh} not one of 0 (StarCrash 1.0), 1 (variational grad-h SPH)")
    if nkernel not in (0, 1, 2):
        _refuse(f"--nkernel {nkernel} not one of 0 (cubic spline), 1 (Wendland C6), "
                f"2 (Wendland C4)")

    # --- the stars
    pos = pos2 = None
    pos_path = pos2_path = None
    if kind.needs_pos:
        pos_path = Path(os.fspath(given.get("pos", base / "pos.sph")))
        pos = _load_pos(pos_path, "pos.sph")
    if kind.needs_pos2:
        pos2_path = Path(os.fspath(given.get("pos2", base / "pos2.sph")))
        pos2 = _load_pos(pos2_path, "pos2.sph")
    if pos is not None:
        gam = float(given.get("gam", pos.gam))
        if abs(gam - pos.gam) > 1e-6 * abs(pos.gam):
            _refuse(f"--gam {gam} contradicts GAM={pos.gam:g} of {pos_path.name}: the relaxed "
                    f"star's entropy A belongs to its GAM")
        if pos2 is not None and abs(pos2.gam - pos.gam) > 1e-6 * abs(pos.gam):
            _refuse(f"{pos2_path.name}: GAM={pos2.gam:g} differs from GAM={pos.gam:g} of "
                    f"{pos_path.name}")
        amns = pos.total_mass
        # nominal radius for the defaults (TRELAX, SEP0, ...): the particle extent, rounded
        rns = _round_sig(_star_radius(pos), 2)
        n = pos.n
        nnopt_default = pos.nnopt
    else:
        gam = float(given.get("gam", 2.0))
        amns = float(given.get("amns", 1.0))
        rns = float(given.get("rns", 1.0))
        n = int(given.get("n", 16000 if kind.method == "lattice" else 8000))
        nnopt_default = 0
    if not gam > 1:
        _refuse(f"--gam {gam} must be > 1")
    if not (amns > 0 and rns > 0):
        _refuse(f"--amns {amns} and --rns {rns} must be > 0")
    if n < 1:
        _refuse(f"--n {n} must be >= 1")
    if kind.unequal and kind.method != "relaxed" and gam < 4.0 / 3.0:
        _refuse(f"--gam {gam} must be >= 4/3 for '{code}' (the mass-radius relation of the "
                f"secondary, spec §9.8)")

    # mass ratio
    if kind.unequal:
        if pos2 is not None:
            qfile = pos2.total_mass / pos.total_mass
            q = float(given.get("qdar", _round_sig(qfile, 6)))
            if abs(q - qfile) > 1e-3 * qfile:
                _refuse(f"--qdar {q} contradicts the mass ratio M2/M1={qfile:.6g} of "
                        f"{pos2_path.name} and {pos_path.name}")
        else:
            q = float(given.get("qdar", 0.5))
        if not 0 < q <= 1:
            _refuse(f"--qdar {q} must be in (0, 1] (QDAR = M2/M1, the lighter star second)")
    else:
        q = 1.0

    tdyn = _round_sig(math.sqrt(rns**3 / amns), 2)   # dynamical time, 2 digits for the defaults
    nnmax = int(given.get("nnmax", form.nnmax))

    # relaxation and times
    forced = kind.forced_nrelax
    nrelax = forced if forced is not None else int(given.get("nrelax", 1))
    relaxing = nrelax > 0
    tf = float(given.get("tf", _round_sig((10.0 if relaxing else 20.0) * tdyn)))
    if not tf > 0:
        _refuse(f"--tf {tf} must be > 0")
    trelax = float(given.get("trelax", _round_sig(tdyn))) if relaxing else 0.0
    if relaxing and not trelax > 0:
        _refuse(f"--trelax {trelax} must be > 0")
    treloff = float(given.get("treloff", tf + 0.05)) if relaxing else tf + 0.05
    if relaxing and not treloff > 0:
        _refuse(f"--treloff {treloff} must be > 0")
    dynamical = (not relaxing) or treloff < tf
    dtout = float(given.get("dtout", _round_sig(tf / 10.0)))
    if not dtout > 0:
        _refuse(f"--dtout {dtout} must be > 0 (time between outNNN.sph dumps; testinput "
                f"requires it too)")

    # artificial viscosity
    if "nav" in given:
        nav = int(given["nav"])
    else:
        nav = form.nav_dynamical if dynamical else 0
    if nav not in AV_DEFAULTS:
        _refuse(f"--nav {nav} not one of 0 (none), 1 (Balsara), 2 (Monaghan), 3 (Hernquist-Katz),"
                f" 4 (Cullen-Dehnen switch)")
    a0, b0, e0 = AV_DEFAULTS[nav]
    if nav == 0 and any(k in given for k in ("alpha", "beta", "eta2")):
        _refuse("--alpha/--beta/--eta2 given with no artificial viscosity (NAV=0); add --nav")
    alpha = float(given.get("alpha", a0))
    beta = float(given.get("beta", b0))
    eta2 = float(given.get("eta2", e0))

    # hyperbolic orbit
    sep0 = 0.0
    rp = vpeak = 0.0
    if kind.stars == 2:
        sep0 = float(given.get("sep0", (3.5 if kind.motion == "hyperbolic" else 3.0) * rns))
        if not sep0 > 0:
            _refuse(f"--sep0 {sep0} must be > 0 for the binary setup '{code}'")
    if kind.motion == "hyperbolic":
        rp = float(given.get("rp", _round_sig(0.5 * rns)))
        vpeak = float(given.get("vpeak", _round_sig(0.3 * math.sqrt(amns / rns))))
        if not (rp > 0 and vpeak > 0):
            _refuse(f"--rp {rp} and --vpeak {vpeak} must be > 0 for '{code}'")
        if rp >= sep0:
            _refuse(f"--rp {rp} must be < --sep0 {sep0}: the stars start outside periastron")
    elif kind.stars == 2:
        r2 = rns
        if kind.unequal:
            r2 = _star_radius(pos2) if pos2 is not None else \
                rns * q ** ((gam - 2.0) / (3.0 * gam - 4.0))
        if sep0 <= rns + r2:
            _refuse(f"--sep0 {sep0} must exceed R1 + R2 = {rns + r2:.4g}: the stars would "
                    f"overlap at the start")

    # particle count and neighbours
    run = inputs.RunInput(tf=tf, gam=gam, n=n, nnopt=1)
    run = replace(run, amns=amns, rns=rns, qdar=q, nnmax=nnmax)
    n1, n2 = expected_particles(kind, run)
    nstar = min(x for x in (n1, n2, pos.n if pos else 0, pos2.n if pos2 else 0) if x > 0)
    by_count = default_nnopt if nkernel == 0 else default_nnopt_wendland
    nnopt = int(given.get("nnopt", nnopt_default or by_count(nstar, nnmax)))
    if nnopt < 2:
        _refuse(f"--nnopt {nnopt} must be >= 2 (the particle itself is counted)")
    if nnopt >= nnmax:
        _refuse(f"--nnopt {nnopt} must be < NNMAX={nnmax} (raise --nnmax)")
    if kind.method == "lattice" and nnopt > nnmax // 2:
        _refuse(f"--nnopt {nnopt} > NNMAX/2={nnmax // 2}: the lattice setups start with about "
                f"2 NNOPT neighbours and would hit the NNMAX cap (raise --nnmax)")
    if nnopt >= nstar:
        _refuse(f"--nnopt {nnopt} must be well below the {nstar} particles of a star "
                f"(raise --n)")

    hmin = float(given.get("hmin", pos.hmin if pos is not None else -1.0))
    hmax = float(given.get("hmax", pos.hmax if pos is not None else rns))
    if hmin > 0 and hmax > 0 and hmax < hmin:
        _refuse(f"--hmax {hmax} must be >= --hmin {hmin} (a value <= 0 switches a clamp off)")

    run = replace(run, dtout=dtout, nnopt=nnopt, nav=nav, alpha=alpha, beta=beta, eta2=eta2,
                  hmin=hmin, hmax=hmax, nrelax=nrelax, trelax=trelax, sep0=sep0, rp=rp,
                  vpeak=vpeak, treloff=treloff,
                  ngravrad=int(given.get("ngravrad", 0)), sol=float(given.get("sol", 1000.0)),
                  ngrav=int(given.get("ngrav", 64)), dumpbytes=int(given.get("dumpbytes", 4)),
                  ndensplot=int(given.get("ndensplot", 0)), ngradh=ngradh, nkernel=nkernel)
    if run.ngravrad == 1 and relaxing and treloff >= tf:
        _refuse("--ngravrad 1 with relaxation over the whole run: radiation reaction acts only "
                "while NRELAX=0")

    # axes
    axes1 = axes2 = None
    if kind.axes_files:
        axes1 = tuple(float(v) for v in given.get("axes1", _axes_default(base, "axes1.sph")))
        if "axes2.sph" in kind.axes_files:
            axes2 = tuple(float(v) for v in given.get("axes2", _axes_default(base, "axes2.sph")))
        for nm, ax in (("axes1", axes1), ("axes2", axes2)):
            if ax is not None and (len(ax) != 3 or not all(v > 0 for v in ax)):
                _refuse(f"--{nm} needs three axis ratios > 0, got {ax}")

    # gravity box
    boxes = star_layout(kind, run, pos, pos2, axes1, axes2)
    ngr = int(given.get("ngr", 2 if kind.motion == "hyperbolic" else 1))
    box = given.get("box")
    lo = np.min([b.lo for b in boxes], axis=0)
    hi = np.max([b.hi for b in boxes], axis=0)
    if box is None:
        if kind.stars == 1:
            half = np.full(3, 1.5 * rns)
        else:
            rmax = max(float(np.max(b.hi - b.lo)) / 2 for b in boxes)
            ext = float(max(np.max(np.abs(lo[:2])), np.max(np.abs(hi[:2])))) + 0.2 * rns
            half = np.array([ext, ext, max(1.3 * rmax, float(max(-lo[2], hi[2])) + 0.2 * rns)])
        half = np.array([_round_sig(v, 3) for v in half])
    else:
        vals = [float(v) for v in (box if isinstance(box, (list, tuple)) else [box])]
        if len(vals) == 1:
            vals = vals * 3
        if len(vals) != 3 or not all(v > 0 for v in vals):
            _refuse(f"--box needs one half-width L or three LX LY LZ, all > 0; got {box}")
        half = np.array(vals)
    if ngr == 1 or ngr == 21 or 90 <= ngr <= 99 or 290 <= ngr <= 299 or ngr == 398:
        run = replace(run, ngr=ngr, xgrmin=-half[0], xgrmax=half[0], ygrmin=-half[1],
                      ygrmax=half[1], zgrmin=-half[2], zgrmax=half[2], xgrlim=half[0],
                      ygrlim=half[1], zgrlim=half[2])
    else:
        if box is not None:
            _refuse(f"--box means nothing with --ngr {ngr} (the box follows the particles)")
        run = replace(run, ngr=ngr, xgrmin=0.0, xgrmax=0.0, ygrmin=0.0, ygrmax=0.0, zgrmin=0.0,
                      zgrmax=0.0, xgrlim=0.0, ygrlim=0.0, zgrlim=0.0)
    if ngr == 1:
        for b in boxes:
            for ax, name in enumerate("xyz"):
                if b.lo[ax] < -half[ax] or b.hi[ax] > half[ax]:
                    _refuse(f"--box {half[ax]:g} in {name} does not cover {b.name} "
                            f"({name} from {b.lo[ax]:.4g} to {b.hi[ax]:.4g}); widen --box or use "
                            f"--ngr 2")
    try:
        inputs.validate(run, "sph.input", iname=code)
    except inputs.InputError as exc:
        raise SetupError(str(exc)) from None
    if code not in inputs.BUILT_INAMES:
        notes.append(f"note: INAME '{code}' may not be available in this build yet "
                     f"(built: {', '.join(inputs.BUILT_INAMES)})")
    return SetupResult(kind=kind, run=run, axes1=axes1, axes2=axes2,  # type: ignore[arg-type]
                       pos_path=pos_path, pos2_path=pos2_path, pos=pos, pos2=pos2,
                       notes=tuple(notes))


def _axes_default(base: Path, name: str) -> tuple[float, float, float]:
    p = base / name
    return read_axes(p) if p.exists() else (1.0, 1.0, 1.0)


# ---------------------------------------------------------------------------------------------
# The dialogue
# ---------------------------------------------------------------------------------------------

#: (choice, question, kind) of the dialogue, in the order of testinput (spec §10.10).
_QUESTIONS: tuple[tuple[str, str, type], ...] = (
    ("amns", "Mass of the (primary) star AMNS", float),
    ("rns", "Radius of the (primary) star RNS", float),
    ("qdar", "Mass ratio QDAR = M2/M1 (<= 1)", float),
    ("sep0", "Initial separation SEP0", float),
    ("rp", "Periastron distance RP", float),
    ("vpeak", "Relative speed at infinity VPEAK", float),
    ("n", "Number of particles N (lattice setups keep about 0.49 N per star)", int),
    ("nnopt", "Target neighbour count NNOPT (self included)", int),
    ("nrelax", "Relaxation NRELAX (0 = dynamics, 1 = drag)", int),
    ("trelax", "Drag time scale TRELAX", float),
    ("tf", "End time TF", float),
    ("treloff", "Switch relaxation off at TRELOFF (> TF: relax the whole run)", float),
    ("dtout", "Time between dumps DTOUT (> 0)", float),
    ("gam", "Adiabatic index GAM", float),
    ("nav", "Artificial viscosity NAV (0 none, 1 Balsara, 2 Monaghan, 3 Hernquist-Katz, "
     "4 Cullen-Dehnen switch)", int),
)


def _needed(kind: SetupKind, name: str, sofar: dict[str, Any]) -> bool:
    single = kind.stars == 1
    relaxed = kind.method == "relaxed"
    if name in ("amns", "rns", "n"):
        return not relaxed
    if name == "qdar":
        return kind.unequal and not relaxed
    if name == "sep0":
        return not single
    if name in ("rp", "vpeak"):
        return kind.motion == "hyperbolic"
    if name == "nrelax":
        return single
    if name in ("trelax", "treloff"):
        return kind.forced_nrelax is None and sofar.get("nrelax", 1) != 0 or \
            kind.forced_nrelax == 2
    if name == "gam":
        return not relaxed
    return True


def ask(iname: str | None, given: dict[str, Any], folder: PathLike,
        read: Callable[[str], str] = input, write: Callable[[str], None] = print
        ) -> tuple[str, dict[str, Any]]:
    """The interactive dialogue: ask for the setup (unless ``iname``) and then only the values
    that setup needs and that ``given`` does not fix already, each with its default shown in
    brackets (Enter keeps it). A bad answer is explained and asked again. Returns the INAME and
    the completed choices. EOF on input raises :class:`SetupError`.
    """
    def prompt(text: str) -> str:
        try:
            return read(text).strip()
        except EOFError:
            raise SetupError("no answer (end of input) in the dialogue of starcrash init") from None

    if iname is None:
        write("Setups:")
        for k in SETUPS.values():
            write(f"  {k.iname}  {k.description}")
        while True:
            ans = prompt("Setup [1es]: ").lower() or "1es"
            if ans in SETUPS:
                iname = ans
                break
            write(f"  unknown setup {ans!r}; choose one of {', '.join(SETUPS)}")
    kind = SETUPS[iname]
    choices = dict(given)
    for name, question, typ in _QUESTIONS:
        if name in choices or not _needed(kind, name, choices):
            continue
        while True:
            try:
                default = getattr(build_setup(iname, choices, folder).run, name)
            except SetupError as exc:
                raise SetupError(f"cannot continue the dialogue: {exc}") from None
            shown = int(default) if typ is int else _round_sig(float(default), 6)
            ans = prompt(f"{question} [{shown}]: ")
            if not ans:
                choices[name] = typ(default)
                break
            try:
                value = typ(ans)
            except ValueError:
                write(f"  {ans!r} is not {'an integer' if typ is int else 'a number'}")
                continue
            trial = dict(choices, **{name: value})
            try:
                build_setup(iname, trial, folder)
            except SetupError as exc:
                write(f"  {exc}")
                continue
            choices[name] = value
            break
        if name == "nav" and choices["nav"] != 0:
            for av in ("alpha", "beta", "eta2"):
                if av in choices:
                    continue
                default = getattr(build_setup(iname, choices, folder).run, av)
                while True:
                    ans = prompt(f"  AV parameter {av.upper()} [{default:g}]: ")
                    if not ans:
                        choices[av] = default
                        break
                    try:
                        choices[av] = float(ans)
                        break
                    except ValueError:
                        write(f"  {ans!r} is not a number")
    if kind.axes_files:
        for nm in ("axes1", "axes2")[:len(kind.axes_files)]:
            if nm in choices:
                continue
            default = getattr(build_setup(iname, choices, folder), nm)
            while True:
                ans = prompt(f"Axis ratios a1 a2 a3 of {'star 1' if nm == 'axes1' else 'star 2'}"
                             f" [{' '.join(f'{v:g}' for v in default)}]: ")
                if not ans:
                    choices[nm] = default
                    break
                try:
                    vals = tuple(float(v) for v in ans.replace(",", " ").split())
                    build_setup(iname, dict(choices, **{nm: vals}), folder)
                except (ValueError, SetupError) as exc:
                    write(f"  {exc}")
                    continue
                choices[nm] = vals
                break
    return iname, choices


# ---------------------------------------------------------------------------------------------
# Writing
# ---------------------------------------------------------------------------------------------


def write_setup(folder: PathLike, result: SetupResult, force: bool = False) -> list[Path]:
    """Write sph.input, sph.init, the axes files and copies of pos.sph / pos2.sph (when they
    come from elsewhere) into ``folder`` (created if missing). Existing files are refused
    (:class:`SetupError`) unless ``force``. Returns the files written."""
    d = Path(os.fspath(folder))
    if d.exists() and not d.is_dir():
        raise SetupError(f"{d}: exists and is not a directory")
    targets = [d / "sph.input", d / "sph.init"] + [d / f for f in result.kind.axes_files]
    copies: list[tuple[Path, Path]] = []
    for src, name in ((result.pos_path, "pos.sph"), (result.pos2_path, "pos2.sph")):
        if src is not None and src.resolve() != (d / name).resolve():
            copies.append((src, d / name))
            # the star's physics file (u and composition, `starcrash b2pos`) goes with it
            phys = scio.pos_physics_path(src)
            if phys.exists():
                copies.append((phys, scio.pos_physics_path(d / name)))
    if not force:
        for t in targets + [c[1] for c in copies]:
            if t.exists():
                raise SetupError(f"{t}: already exists (use --force to overwrite)")
    d.mkdir(parents=True, exist_ok=True)
    inputs.write_input(d / "sph.input", result.run)
    inputs.write_init(d / "sph.init", result.iname)
    written = [d / "sph.input", d / "sph.init"]
    if result.axes1 is not None:
        write_axes(d / "axes1.sph", result.axes1)
        written.append(d / "axes1.sph")
    if result.axes2 is not None:
        write_axes(d / "axes2.sph", result.axes2)
        written.append(d / "axes2.sph")
    for src, dst in copies:
        shutil.copyfile(src, dst)
        written.append(dst)
    return written


def summary(result: SetupResult, folder: PathLike, written: list[Path]) -> str:
    """The printed summary of ``starcrash init``: setup, stars, times, box, files, next step."""
    r, k = result.run, result.kind
    tdyn = math.sqrt(r.rns**3 / r.amns)
    n1, n2 = expected_particles(k, r)
    if result.pos is not None:
        n1 = result.pos.n
        n2 = result.pos2.n if result.pos2 is not None else (result.pos.n if k.stars == 2 else 0)
    lines = [f"starcrash init: {k.iname} -- {k.description}"]
    if k.stars == 1:
        lines.append(f"  star        M = {r.amns:g}, R = {r.rns:g}, GAM = {r.gam:g} "
                     f"(polytrope n = {1 / (r.gam - 1):.3g}), about {n1} particles")
    else:
        m2 = result.pos2.total_mass if result.pos2 is not None else r.qdar * r.amns
        r2 = _star_radius(result.pos2) if result.pos2 is not None else \
            (secondary_radius(r) if k.unequal else r.rns)
        lines.append(f"  star 1      M = {r.amns:.4g}, R = {r.rns:.4g}, {n1 or '?'} particles")
        lines.append(f"  star 2      M = {m2 if k.unequal else r.amns:.4g}, "
                     f"R = {r2:.4g}, {n2 or '?'} particles   (GAM = {r.gam:g})")
        lines.append(f"  orbit       SEP0 = {r.sep0:g}" + (
            f", RP = {r.rp:g}, VPEAK = {r.vpeak:g}" if k.motion == "hyperbolic" else "")
            + (f", QDAR = {r.qdar:g}" if k.unequal else ""))
    lines.append(f"  neighbours  NNOPT = {r.nnopt} (NNMAX = {r.nnmax})")
    relax = "no relaxation (NRELAX = 0)" if r.nrelax == 0 else (
        f"NRELAX = {r.nrelax}, TRELAX = {r.trelax:g}, " + (
            "relaxing the whole run" if r.treloff >= r.tf
            else f"relaxation off at t = {r.treloff:g}"))
    lines.append(f"  time        TF = {r.tf:g} (t_dyn = sqrt(R^3/M) = {tdyn:.4g}), DTOUT = "
                 f"{r.dtout:g} ({int(math.ceil(r.tf / r.dtout)) + 1} dumps), {relax}")
    av = {0: "none", 1: "Balsara", 2: "Monaghan", 3: "Hernquist-Katz",
          4: "Cullen-Dehnen switch"}[r.nav]
    lines.append(f"  viscosity   NAV = {r.nav} ({av})" + (
        f", ALPHA = {r.alpha:g}{' (maximum)' if r.nav == 4 else ''}, BETA = {r.beta:g}, "
        f"ETA2 = {r.eta2:g}" if r.nav else ""))
    lines.append(f"  formulation {variables.formulation(r.ngradh, r.nkernel, r.nav)}")
    if r.ngr == 1:
        lines.append(f"  gravity     NGR = 1, box x +-{r.xgrmax:g}, y +-{r.ygrmax:g}, "
                     f"z +-{r.zgrmax:g}, {r.ngrav}^3 nodes")
    else:
        lines.append(f"  gravity     NGR = {r.ngr}" + (" (box = particle extent)"
                                                        if r.ngr == 2 else ""))
    lines.append("  wrote       " + ", ".join(str(p) for p in written))
    lines.extend(f"  {n}" for n in result.notes)
    lines.append(f"  next        starcrash run {folder}")
    return "\n".join(lines)
