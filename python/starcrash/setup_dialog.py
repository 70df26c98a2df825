"""``starcrash init``: write the input files of a new run (the job of the original ``testinput``).

Spec §10.10 describes the interactive generator of StarCrash 1.0; this module does the same
job from options or from a short dialogue, with sensible defaults, and refuses unknown or
contradictory choices with the reason (:class:`SetupError`, a ``ValueError``):

* :data:`SETUPS` -- the twelve setups (INAME) of StarCrash 1.0 and 'erg' (a star from a MESA
  profile, StarSmasher's setup), and what each needs (stars, files, forced NRELAX).
* :func:`build_setup` -- a validated :class:`starcrash.inputs.RunInput` (+ axes) for one setup
  from a dict of choices; missing choices get defaults.
* :func:`star_layout` -- the centres and extents of the stars a setup will build (used here for
  the default gravity box and by ``starcrash run`` to check that the box covers the stars).
* :func:`ask` -- the interactive dialogue (asks only what the chosen setup needs).
* :func:`write_setup` -- write sph.input, sph.init, axes1.sph / axes2.sph (and copy pos.sph /
  pos2.sph, or the MESA profile of 'erg') into a folder.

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

'erg' (README "Stars from MESA profiles"): the star of the MESA profile ``profile`` (copied into
the folder, PROFILEFILE = its file name), in the code units MUNIT [g], RUNIT [cm] (defaults 1
Msun, 1 Rsun, G = 1); AMNS and RNS are written as the profile's mass and radius (4 digits, for
the reports: the setup takes the star from the profile). Always the modern formulation (StarCrash
1.0 has no such setup), NINTVAR = 2, NEOS = 1 (gas + radiation; 0: P = (GAM - 1) rho u with GAM =
5/3 on the profile's P/rho^GAM), STELLAREVOLUTIONCODETYPE = 1, N = 20000 (the stretched
lattice's target count), DENSITYEXPONENT = 0.5, no h clamp, NGR = 2 (XGRLIM.. = 3 R for the limit
modes), and with t_dyn = sqrt(R^3/M) of the profile's star: TRELAX = t_dyn/2, TF = 5 t_dyn,
DTOUT = TF/5 (the Sun: TRELAX = 0.5, TF = 5, DTOUT = 1). MCO > 0 (a core point mass, MUNIT) needs
HCO > 0 (its softening, RUNIT) and must be below the star's mass.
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

from . import inputs, mesa, variables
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
    method: str                #: 'lattice', 'montecarlo', 'relaxed' (from pos.sph) or 'profile'
    motion: str                #: 'single', 'corotating', 'irrotational' or 'hyperbolic'

    @property
    def needs_pos(self) -> bool:
        """Reads the relaxed star 1 from pos.sph."""
        return self.method == "relaxed"

    @property
    def needs_profile(self) -> bool:
        """Builds its star from a stellar-evolution profile (PROFILEFILE, INAME 'erg')."""
        return self.method == "profile"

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
    SetupKind("erg", "single star from a MESA profile (StarSmasher's setup), stretched lattice",
              1, False, "profile", "single"),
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


#: An encounter on the Kepler orbit of E0 >= 0 with SEP0 = 0 starts where the companion's
#: tidal acceleration across each star is this fraction of its surface gravity (the core's
#: setups_binary.tide_start).
TIDE_START = 0.01


def encounter_start(run: inputs.RunInput, pos: scio.Pos, pos2: scio.Pos | None = None) -> float:
    """The separation at which hy1 / hyq start (length units): SEP0, unless E0 >= 0 and
    SEP0 = 0; then where the companion's tide across each star, 2 m_j r_i / r^3, is
    :data:`TIDE_START` of its surface gravity m_i / r_i^2 (r_i: its outermost particle), but at
    least RP and at most a bound orbit's apocentre RP (1+E0)/(1-E0) (the core's
    setups_binary.encounter_separation). ``pos2`` is star 2 (hyq; None: a copy of ``pos``)."""
    if run.e0 < 0 or run.sep0 > 0:
        return float(run.sep0)
    second = pos if pos2 is None else pos2
    m1, m2 = pos.total_mass, second.total_mass
    r1, r2 = _star_radius(pos), _star_radius(second)
    r0 = max(r1 * (2.0 * m2 / (TIDE_START * m1)) ** (1.0 / 3.0),
             r2 * (2.0 * m1 / (TIDE_START * m2)) ** (1.0 / 3.0), run.rp)
    if run.e0 < 1:
        r0 = min(r0, run.rp * (1.0 + run.e0) / (1.0 - run.e0))
    return r0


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
        sep = encounter_start(run, pos, pos2 if k.unequal else None)
        if k.unequal:
            qf = pos2.total_mass / pos.total_mass
            rd = sep / math.sqrt(3.0)
            s1, s2 = -rd * qf / (1 + qf) * one, rd / (1 + qf) * one
            b1, b2 = pos, pos2
        else:
            rd = sep / math.sqrt(12.0)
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
    setups: the counts of pos.sph / pos2.sph are not known here (0). 'erg': N, the target of
    its stretched lattice in the unit ball (20000 gives 20113).
    """
    if kind.method == "relaxed":
        return 0, 0
    if kind.method == "profile":
        return run.n, 0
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
#: 'axes1', 'axes2', 'legacy' and 'profile').
CHOICES: tuple[str, ...] = (
    "n", "nnopt", "gam", "amns", "rns", "tf", "dtout", "nrelax", "trelax", "treloff", "sep0",
    "qdar", "rp", "vpeak", "e0", "nav", "alpha", "beta", "eta2", "ngr", "box", "hmin", "hmax",
    "ngravrad", "sol", "ngrav", "nnmax", "dumpbytes", "ndensplot", "pos", "pos2", "axes1",
    "axes2", "ngradh", "nkernel", "legacy", "profile", "neos", "densityexponent", "mco", "hco",
    "munit", "runit",
)

#: The choices only the profile setup 'erg' takes (the profile, its physics and code units).
PROFILE_CHOICES: tuple[str, ...] = ("profile", "neos", "densityexponent", "mco", "hco", "munit",
                                    "runit")

#: 'erg' defaults: N (the stretched lattice's target count), GAM (NEOS = 0; written for NEOS = 1
#: too), and TF, TRELAX in units of the profile star's t_dyn = sqrt(R^3/M), DTOUT = TF/5 (the
#: Sun of README "Stars from MESA profiles": TF = 5, TRELAX = 0.5, DTOUT = 1), the half-width of
#: the limit box XGRLIM.. in units of its radius.
ERG_N = 20000
ERG_GAM = 5.0 / 3.0
ERG_TF_TDYN = 5.0
ERG_TRELAX_TDYN = 0.5
ERG_DUMPS = 5
ERG_LIMIT_RADII = 3.0

#: The variables of an 'erg' sph.input written even at their defaults (so that the file shows
#: the star's setup: the reader, the EOS and thermal variable, the placement).
ERG_WRITTEN: tuple[str, ...] = ("neos", "nintvar", "profilefile", "stellarevolutioncodetype",
                                "densityexponent")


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
    profile_path: Path | None = None           #: 'erg': the MESA profile given (copied)
    profile: mesa.MesaProfile | None = None    #: 'erg': that profile, read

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
    if kind.needs_profile:
        if given.get("legacy"):
            _refuse(f"--legacy is not possible for '{code}': StarCrash 1.0 has no setup from a "
                    f"stellar profile (StarSmasher's INAME 'erg'); leave --legacy out")
        if "profile" not in given:
            _refuse(f"--profile PATH is needed for '{code}': the MESA profile (profileN.data) "
                    f"of the star")
        for name in ("amns", "rns"):
            if name in given:
                _refuse(f"{_opt(name)} cannot be chosen for '{code}': the star's mass and "
                        f"radius come from the profile (in MUNIT, RUNIT: --munit, --runit)")
        if "gam" in given and int(given.get("neos", 1)) == 1:
            _refuse(f"--gam means nothing for '{code}' with NEOS=1 (gas + radiation has its "
                    f"own Gamma_1); --neos 0 takes P = (GAM-1) rho u")
        if "hco" in given and not float(given.get("mco", 0.0)) > 0:
            _refuse("--hco means nothing without --mco > 0 (HCO softens the core point mass "
                    "MCO)")
    else:
        for name in PROFILE_CHOICES:
            if name in given:
                _refuse(f"{_opt(name)} is only for the MESA-profile setup 'erg', not '{code}'")
    for name in ("sep0",):
        if single and name in given:
            _refuse(f"{_opt(name)} is meaningless for the single-star setup '{code}'")
    if "qdar" in given and not kind.unequal:
        _refuse(f"--qdar is only for unequal-mass setups (2qs, 2qm, 2qr, 2iq, hyq), not '{code}'")
    for name in ("rp", "vpeak", "e0"):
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


def _load_profile(path: PathLike) -> mesa.MesaProfile:
    """Read the MESA profile of 'erg'; a bad one is refused with the reader's one line."""
    try:
        return mesa.read_mesa_profile(path)
    except mesa.MesaProfileError as exc:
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
    the choices ``ngradh``, ``nkernel`` and ``nav`` override it. 'erg' reads its star from the
    choice ``profile`` (a MESA profile; a bad one is refused with :mod:`starcrash.mesa`'s line).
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
    profile: mesa.MesaProfile | None = None
    profile_path: Path | None = None
    mstar = rstar = 0.0
    if kind.needs_profile:
        profile_path = Path(os.fspath(given["profile"]))
        profile = _load_profile(profile_path)
        munit = float(given.get("munit", variables.by_name("munit").default))
        runit = float(given.get("runit", variables.by_name("runit").default))
        if not (munit > 0 and runit > 0 and math.isfinite(munit) and math.isfinite(runit)):
            _refuse(f"--munit {munit:g} and --runit {runit:g} must be > 0 (the code's mass unit "
                    f"in g and length unit in cm)")
        # the core's numbers (setups_profile): the mass column at the surface, the surface radius
        mstar = float(profile.mass_g[-1]) / munit
        rstar = float(profile.star_radius_cm) / runit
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
    elif profile is not None:
        gam = float(given.get("gam", ERG_GAM))
        amns = _round_sig(mstar, 4)   # for the reports; the setup takes the profile's
        rns = _round_sig(rstar, 4)
        n = int(given.get("n", ERG_N))
        nnopt_default = 0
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

    if profile is not None:
        tdyn = _round_sig(math.sqrt(rstar**3 / mstar), 2)
    else:
        tdyn = _round_sig(math.sqrt(rns**3 / amns), 2)   # dynamical time, 2 digits for the defaults
    nnmax = int(given.get("nnmax", form.nnmax))

    # relaxation and times
    forced = kind.forced_nrelax
    nrelax = forced if forced is not None else int(given.get("nrelax", 1))
    relaxing = nrelax > 0
    if profile is not None:
        tf_default = _round_sig(ERG_TF_TDYN * tdyn)
        trelax_default = _round_sig(ERG_TRELAX_TDYN * tdyn)
    else:
        tf_default = _round_sig((10.0 if relaxing else 20.0) * tdyn)
        trelax_default = _round_sig(tdyn)
    tf = float(given.get("tf", tf_default))
    if not tf > 0:
        _refuse(f"--tf {tf} must be > 0")
    trelax = float(given.get("trelax", trelax_default)) if relaxing else 0.0
    if relaxing and not trelax > 0:
        _refuse(f"--trelax {trelax} must be > 0")
    treloff = float(given.get("treloff", tf + 0.05)) if relaxing else tf + 0.05
    if relaxing and not treloff > 0:
        _refuse(f"--treloff {treloff} must be > 0")
    dynamical = (not relaxing) or treloff < tf
    dtout = float(given.get("dtout", _round_sig(tf / (ERG_DUMPS if profile is not None
                                                      else 10.0))))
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
    e0 = float(given.get("e0", -1.0))
    kepler = "e0" in given  # the Kepler orbit of RP and E0 (hy1, hyq)
    if kepler and not e0 >= 0:
        _refuse(f"--e0 {e0} must be >= 0 (the eccentricity of the orbit)")
    if kepler and "vpeak" in given:
        _refuse("--vpeak and --e0 both given: RP and E0 fix the orbit and its speed at infinity")
    if kind.stars == 2:
        # SEP0 = 0 with --e0: the setup starts the stars where they are undisturbed
        sep0 = float(given.get("sep0", 0.0 if kepler else
                               (3.5 if kind.motion == "hyperbolic" else 3.0) * rns))
        if not (sep0 > 0 or (kepler and sep0 == 0)):
            _refuse(f"--sep0 {sep0} must be > 0 for the binary setup '{code}'"
                    + (" (or 0 with --e0: the setup chooses it)" if kepler else ""))
    if kind.motion == "hyperbolic":
        rp = float(given.get("rp", _round_sig(0.5 * rns)))
        vpeak = 0.0 if kepler else float(given.get("vpeak", _round_sig(0.3 * math.sqrt(amns
                                                                                    / rns))))
        if not (rp > 0 and (vpeak > 0 or kepler)):
            _refuse(f"--rp {rp} and --vpeak {vpeak} must be > 0 for '{code}'")
        if sep0 > 0 and rp >= sep0:
            _refuse(f"--rp {rp} must be < --sep0 {sep0}: the stars start outside periastron")
        if kepler and sep0 > 0 and e0 < 1 and sep0 > rp * (1 + e0) / (1 - e0):
            _refuse(f"--sep0 {sep0} must be <= the apocentre RP (1+E0)/(1-E0) = "
                    f"{rp * (1 + e0) / (1 - e0):.6g} of the orbit of --e0 {e0} (or 0: the setup "
                    f"chooses it)")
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
    # no h clamp for a profile star (its envelope's h grow with the falling density)
    hmax = float(given.get("hmax", pos.hmax if pos is not None else
                           (-1.0 if profile is not None else rns)))
    if hmin > 0 and hmax > 0 and hmax < hmin:
        _refuse(f"--hmax {hmax} must be >= --hmin {hmin} (a value <= 0 switches a clamp off)")

    run = replace(run, dtout=dtout, nnopt=nnopt, nav=nav, alpha=alpha, beta=beta, eta2=eta2,
                  hmin=hmin, hmax=hmax, nrelax=nrelax, trelax=trelax, sep0=sep0, rp=rp,
                  vpeak=vpeak, e0=e0, treloff=treloff,
                  ngravrad=int(given.get("ngravrad", 0)), sol=float(given.get("sol", 1000.0)),
                  ngrav=int(given.get("ngrav", 64)), dumpbytes=int(given.get("dumpbytes", 4)),
                  ndensplot=int(given.get("ndensplot", 0)), ngradh=ngradh, nkernel=nkernel)
    if run.ngravrad == 1 and relaxing and treloff >= tf:
        _refuse("--ngravrad 1 with relaxation over the whole run: radiation reaction acts only "
                "while NRELAX=0")
    if profile is not None:
        run = _profile_physics(run, given, profile_path, mstar)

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
    ngr = int(given.get("ngr", 2 if kind.motion == "hyperbolic" or profile is not None
                        else 1))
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
        if profile is not None and ngr == 2:
            # the particle extent is the box; limits of 3 R ready for NGR = 21, 9x, 29x
            lim = _round_sig(ERG_LIMIT_RADII * rstar, 2)
            run = replace(run, xgrlim=lim, ygrlim=lim, zgrlim=lim)
    if ngr == 1:
        for b in boxes:
            for ax, name in enumerate("xyz"):
                if b.lo[ax] < -half[ax] or b.hi[ax] > half[ax]:
                    _refuse(f"--box {half[ax]:g} in {name} does not cover {b.name} "
                            f"({name} from {b.lo[ax]:.4g} to {b.hi[ax]:.4g}); widen --box or use "
                            f"--ngr 2")
        if profile is not None and rstar > float(np.min(half)):
            _refuse(f"--box {float(np.min(half)):g} does not hold the star of "
                    f"{profile_path.name} (radius {rstar:.6g} in RUNIT); widen --box or use "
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
                       notes=tuple(notes), profile_path=profile_path, profile=profile)


def _profile_physics(run: inputs.RunInput, given: dict[str, Any], profile_path: Path,
                     mstar: float) -> inputs.RunInput:
    """The 'erg' variables of ``run``: PROFILEFILE (the file name: the copy in the run folder),
    STELLAREVOLUTIONCODETYPE = 1 (MESA), NINTVAR = 2, NEOS (default 1), DENSITYEXPONENT, MCO
    [MUNIT] and HCO [RUNIT] (the core's rules, with the option named: MCO below the star's
    mass ``mstar`` [MUNIT], HCO > 0 with MCO > 0), MUNIT [g] and RUNIT [cm]."""
    neos = int(given.get("neos", 1))
    if neos not in (0, 1):
        _refuse(f"--neos {neos} not one of 0 (P = (GAM-1) rho u), 1 (ideal gas + radiation)")
    name = profile_path.name
    if name in ("sph.input", "sph.init", "restart.sph"):
        _refuse(f"--profile {profile_path}: its copy in the run folder would replace {name}; "
                f"rename the profile")
    if len(name) > variables.by_name("profilefile").length:
        _refuse(f"--profile {profile_path}: the file name has more than "
                f"{variables.by_name('profilefile').length} characters (PROFILEFILE)")
    mco = float(given.get("mco", 0.0))
    if not mco >= 0:
        _refuse(f"--mco {mco:g}: MCO must be >= 0 (the core point mass in MUNIT; 0: none)")
    if mco >= mstar:
        _refuse(f"--mco {mco:g}: MCO must be below the mass {mstar:.6g} (in MUNIT) of the star "
                f"of PROFILEFILE={name}")
    hco = float(given.get("hco", 0.0))
    if mco > 0 and "hco" not in given:
        _refuse(f"--mco {mco:g} needs --hco: HCO must be > 0 with MCO > 0 (the softening length "
                f"of the core point mass in RUNIT)")
    if mco > 0 and not hco > 0:
        _refuse(f"--hco {hco:g}: HCO must be > 0 with MCO = {mco:g} (the softening length of "
                f"the core point mass in RUNIT)")
    return replace(run, profilefile=name, stellarevolutioncodetype=1, nintvar=2, neos=neos,
                   densityexponent=float(given.get("densityexponent",
                                                   variables.by_name("densityexponent").default)),
                   mco=mco, hco=hco,
                   munit=float(given.get("munit", variables.by_name("munit").default)),
                   runit=float(given.get("runit", variables.by_name("runit").default)))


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
    ("neos", "Equation of state NEOS (0 P = (GAM-1) rho u, 1 ideal gas + radiation)", int),
    ("gam", "Adiabatic index GAM", float),
    ("nav", "Artificial viscosity NAV (0 none, 1 Balsara, 2 Monaghan, 3 Hernquist-Katz, "
     "4 Cullen-Dehnen switch)", int),
    ("densityexponent", "Particle number density ~ rho^DENSITYEXPONENT (1: equal masses)",
     float),
)


def _needed(kind: SetupKind, name: str, sofar: dict[str, Any]) -> bool:
    single = kind.stars == 1
    relaxed = kind.method == "relaxed"
    profile = kind.needs_profile
    if name in ("neos", "densityexponent"):
        return profile
    if name == "gam" and profile:
        return int(sofar.get("neos", 1)) == 0
    if name in ("amns", "rns"):
        return not relaxed and not profile
    if name == "n":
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
    if kind.needs_profile and "profile" not in choices:
        if choices.get("legacy"):
            _check_allowed(kind, choices)   # refuses --legacy before asking anything
        while True:
            ans = prompt("MESA profile (profileN.data) of the star, PROFILEFILE: ")
            if not ans:
                write("  the setup 'erg' needs the path of a MESA profile")
                continue
            try:
                _load_profile(ans)
            except SetupError as exc:
                write(f"  {exc}")
                continue
            choices["profile"] = ans
            break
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
    if kind.needs_profile and "mco" not in choices:
        while True:
            ans = prompt("Core point mass MCO in MUNIT (0 = none) [0]: ")
            try:
                mco = float(ans) if ans else 0.0
            except ValueError:
                write(f"  {ans!r} is not a number")
                continue
            if mco == 0:
                break
            ans = prompt("  Its softening length HCO in RUNIT (> 0): ")
            try:
                hco = float(ans)
                build_setup(iname, dict(choices, mco=mco, hco=hco), folder)
            except (ValueError, SetupError) as exc:
                write(f"  {exc}")
                continue
            choices.update(mco=mco, hco=hco)
            break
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
    """Write sph.input, sph.init, the axes files and copies of pos.sph / pos2.sph and of the
    MESA profile of 'erg' (when they come from elsewhere) into ``folder`` (created if missing).
    Existing files are refused (:class:`SetupError`) unless ``force``. Returns the files
    written."""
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
    src = result.profile_path
    if src is not None and src.resolve() != (d / src.name).resolve():
        copies.append((src, d / src.name))   # PROFILEFILE is relative to the run folder
    if not force:
        for t in targets + [c[1] for c in copies]:
            if t.exists():
                raise SetupError(f"{t}: already exists (use --force to overwrite)")
    d.mkdir(parents=True, exist_ok=True)
    if result.kind.needs_profile:
        _write_input_showing(d / "sph.input", result.run, ERG_WRITTEN)
    else:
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


def _write_input_showing(path: Path, run: inputs.RunInput, names: tuple[str, ...]) -> None:
    """:func:`starcrash.inputs.write_input` of ``run``, with the variables ``names`` written
    even at their defaults (in the table's order; reading back gives the same values)."""
    inputs.write_input(path, run)
    kept = {ln.split("=", 1)[0].strip().lower() for ln in path.read_text().splitlines()}
    inputs.write_input(path, run, include_defaults=True)
    lines = [ln for ln in path.read_text().splitlines()
             if "=" not in ln or ln.split("=", 1)[0].strip().lower() in kept.union(names)]
    scio.atomic_write_bytes(path, ("\n".join(lines) + "\n").encode("ascii"))


def summary(result: SetupResult, folder: PathLike, written: list[Path]) -> str:
    """The printed summary of ``starcrash init``: setup, stars, times, box, files, next step."""
    r, k = result.run, result.kind
    tdyn = math.sqrt(r.rns**3 / r.amns)
    n1, n2 = expected_particles(k, r)
    if result.pos is not None:
        n1 = result.pos.n
        n2 = result.pos2.n if result.pos2 is not None else (result.pos.n if k.stars == 2 else 0)
    lines = [f"starcrash init: {k.iname} -- {k.description}"]
    if result.profile is not None:
        msun = r.munit / variables.by_name("munit").default
        rsun = r.runit / variables.by_name("runit").default
        units = "" if (msun, rsun) == (1.0, 1.0) else \
            f" (MUNIT = {r.munit:.6g} g, RUNIT = {r.runit:.6g} cm)"
        lines.append(f"  star        {r.profilefile}: M = {r.amns:g}, R = {r.rns:g}{units}, "
                     f"about {n1} particles (DENSITYEXPONENT = {r.densityexponent:g})")
        eos = {0: f"P = (GAM-1) rho u, GAM = {r.gam:.6g}", 1: "ideal gas + radiation"}[r.neos]
        lines.append(f"  physics     NEOS = {r.neos} ({eos}), NINTVAR = 2 (u)" + (
            f", core point mass MCO = {r.mco:g}, HCO = {r.hco:g}" if r.mco > 0 else ""))
    elif k.stars == 1:
        lines.append(f"  star        M = {r.amns:g}, R = {r.rns:g}, GAM = {r.gam:g} "
                     f"(polytrope n = {1 / (r.gam - 1):.3g}), about {n1} particles")
    else:
        m2 = result.pos2.total_mass if result.pos2 is not None else r.qdar * r.amns
        r2 = _star_radius(result.pos2) if result.pos2 is not None else \
            (secondary_radius(r) if k.unequal else r.rns)
        lines.append(f"  star 1      M = {r.amns:.4g}, R = {r.rns:.4g}, {n1 or '?'} particles")
        lines.append(f"  star 2      M = {m2 if k.unequal else r.amns:.4g}, "
                     f"R = {r2:.4g}, {n2 or '?'} particles   (GAM = {r.gam:g})")
        if k.motion == "hyperbolic" and r.e0 >= 0:
            start = encounter_start(r, result.pos, result.pos2)
            orbit = (f"  orbit       Kepler, RP = {r.rp:g}, E0 = {r.e0:g}, starting at "
                     f"SEP0 = {start:.4g}" + (" (chosen: the stars undisturbed)"
                                              if r.sep0 == 0 else ""))
        else:
            orbit = f"  orbit       SEP0 = {r.sep0:g}" + (
                f", RP = {r.rp:g}, VPEAK = {r.vpeak:g}" if k.motion == "hyperbolic" else "")
        lines.append(orbit + (f", QDAR = {r.qdar:g}" if k.unequal else ""))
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
