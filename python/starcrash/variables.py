"""The one table of the run-input variables: &INPUT (``sph.input``) and &INITT (``sph.init``).

Every rule about a single variable lives here and nowhere else: its name, type, default (none:
the variable is required), allowed values or range, the setups that use it and a one-line
description. Both readers take their declarations, defaults and range checks from it:

* Python: :mod:`starcrash.inputs` builds :class:`~starcrash.inputs.RunInput`, the reader's
  type table and :func:`~starcrash.inputs.validate`'s range checks from :data:`VARIABLES`;
* ``starcrash.x``: meson runs this file as a script at build time (``python variables.py
  OUTDIR``, meson.build ``input_table``), which writes the Fortran includes of module
  ``params`` (fortran/params.f90): the declarations with their defaults, the &INPUT namelist
  group, the name/type/rule arrays that ``input_reader`` (fortran/input_reader.f90) and
  ``params.check_input`` loop over, and an accessor by index. The includes are build outputs,
  never committed; an edit here reconfigures the build and recompiles the core.

This file imports nothing but the standard library (meson runs it before the package is built).

The rules that involve several variables stay code, in both readers: they are named in
:data:`CROSS_RULES` (``inputs._CROSS_CHECKS`` and ``params.check_input`` implement each one by
that name, tests/test_variables.py checks that both lists agree and that every rule has a case
that both entry points refuse with the same message). :data:`CHECK_ORDER` is the order in which
the checks run (the first failing one is reported); a variable with a rule that it does not name
is checked after the listed ones, in table order, so adding a variable is one edit here plus the
code that uses it.

A rule is a short string: ``"> 0"``, ``">= 2"``, ``"in 0,1,2,3"`` (one of the values),
``"in (0, 1]"`` (an interval), ``"even >= 8"``, or for INAME ``"one of KNOWN"``.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass

__all__ = ["BINARY_SETUPS", "CHECK_ORDER", "CROSS_RULES", "GRADH_SELF_COUNT", "GRADH_SELF_TEXT",
           "HYPERBOLIC_SETUPS", "KERNEL_NAMES", "KNOWN_INAMES", "NAV_NAMES", "NGRADH_NAMES",
           "QBINARY_SETUPS", "VARIABLES", "Rule", "Variable", "by_name", "formulation",
           "fortran_includes", "parse_rule", "readme_table"]

#: The twelve setups of spec §1.4 / §9.13, in the order of the spec, then erg (a MESA star).
KNOWN_INAMES: tuple[str, ...] = ("1em", "1es", "2cs", "2cm", "2cr", "2qs", "2qm", "2qr",
                                 "2i1", "2iq", "hy1", "hyq", "erg")
#: Setups that build two stars (SEP0 is their separation).
BINARY_SETUPS: tuple[str, ...] = ("2cs", "2cm", "2cr", "2qs", "2qm", "2qr", "2i1", "2iq",
                                  "hy1", "hyq")
#: Binaries of unequal mass built from the polytropic mass-radius law.
QBINARY_SETUPS: tuple[str, ...] = ("2qs", "2qm", "2qr")
#: Hyperbolic encounters.
HYPERBOLIC_SETUPS: tuple[str, ...] = ("hy1", "hyq")
#: Binaries whose SEP0 is always given (the hyperbolic setups check theirs by the rule
#: encounter_orbit: with E0 >= 0 a zero SEP0 chooses the start).
_ORBIT_FIXED = tuple(s for s in BINARY_SETUPS if s not in HYPERBOLIC_SETUPS)
_ALL = KNOWN_INAMES
_NEW_STAR = ("1em", "1es", "2cs", "2cm", "2qs", "2qm")  # setups that build a polytrope from N
_PROFILE_STAR = ("erg",)  # the setup that builds a star from a stellar-evolution profile


@dataclass(frozen=True)
class Rule:
    """A parsed rule: ``op`` is '>', '>=', 'in' (values), 'interval' or 'even>='."""

    op: str
    bound: float = 0.0          #: '>', '>=', 'even>=': the bound; 'interval': the lower end
    upper: float = 0.0          #: 'interval': the (closed) upper end
    values: tuple[int, ...] = ()  #: 'in': the allowed values
    text: str = ""              #: how the bound reads in a message: '0', '4/3', '0,1,2,3', '(0, 1]'


def parse_rule(text: str) -> Rule:
    """Parse a rule string of the table (see the module docstring)."""
    t = text.strip()

    def num(s: str) -> float:
        """A bound: a number or a fraction 'a/b'."""
        s = s.strip()
        if "/" in s:
            a, b = s.split("/")
            return float(a) / float(b)
        return float(s)

    if t.startswith("even >="):
        b = t[len("even >="):].strip()
        return Rule("even>=", num(b), text=b)
    if t.startswith(">="):
        b = t[2:].strip()
        return Rule(">=", num(b), text=b)
    if t.startswith(">"):
        b = t[1:].strip()
        return Rule(">", num(b), text=b)
    if t.startswith("in ("):
        body = t[3:].strip()
        if not body.endswith("]"):
            raise ValueError(f"only (a, b] intervals are supported: {text!r}")
        lo, hi = body[1:-1].split(",")
        return Rule("interval", num(lo), num(hi), text=body)
    if t.startswith("in "):
        vals = tuple(int(v) for v in t[3:].split(","))
        return Rule("in", values=vals, text=",".join(str(v) for v in vals))
    raise ValueError(f"unknown rule {text!r}")


@dataclass(frozen=True)
class Variable:
    """One namelist variable."""

    name: str                       #: lower case, as in the file
    type: str                       #: 'int', 'real' or 'str'
    default: int | float | str | None  #: None: required
    doc: str                        #: one-line description
    rule: str | None = None         #: allowed values or range (always)
    note: str = ""                  #: text appended to the rule's message
    new_run_only: bool = False      #: the rule applies to a new run only (not to a restart)
    setup_rule: str | None = None   #: a stricter rule for the setups in ``setup_rule_for``
    setup_rule_for: tuple[str, ...] = ()
    setups: tuple[str, ...] = _ALL  #: the setups that use the variable
    group: str = "input"            #: 'input' (&INPUT) or 'initt' (&INITT)
    origin: str = "1.0"             #: '1.0': a variable of StarCrash 1.0; 'starcrash': added here
    fortran: str = ""               #: the Fortran variable when it differs from the name
    length: int = 0                 #: 'str': the Fortran length
    initial: int | float = 0        #: required: the core's value before a reader sets it

    @property
    def required(self) -> bool:
        """No default: the file must give it."""
        return self.default is None

    @property
    def fname(self) -> str:
        """The name of the Fortran variable in module params."""
        return self.fortran or self.name

    @property
    def parsed(self) -> Rule | None:
        """:attr:`rule` parsed."""
        return parse_rule(self.rule) if self.rule else None

    @property
    def parsed_setup(self) -> Rule | None:
        """:attr:`setup_rule` parsed."""
        return parse_rule(self.setup_rule) if self.setup_rule else None


_V = Variable
_R = "1.0"
_S = "starcrash"
_NGR_NOTE = " (0, 1, 2, 21, 90-99, 290-299, 398; other values > 1 behave like 2)"

#: The variables, &INPUT in the order of the namelist (spec §1.3, then §1.5), then &INITT.
VARIABLES: tuple[Variable, ...] = (
    _V("tf", "real", None, "end time of the run [time]", rule="> 0"),
    _V("dtout", "real", 0.0, ">0: time between dumps; <0: every INT(|DTOUT|) iterations; 0: none"),
    _V("gam", "real", None, "adiabatic index Gamma", rule="> 1", initial=2.0,
       setup_rule="> 4/3", setup_rule_for=QBINARY_SETUPS),
    _V("n", "int", None, "requested particle count (its meaning depends on the setup, spec §9)",
       rule=">= 1", new_run_only=True, setups=_NEW_STAR + _PROFILE_STAR, fortran="n_input"),
    _V("nnopt", "int", None, "target neighbour count, the particle itself included", rule=">= 2",
       note=" (the particle itself is counted)", initial=48),
    _V("nav", "int", 0, "artificial viscosity: 0 none, 1 Balsara, 2 Monaghan, 3 Hernquist-Katz, "
       "4 Monaghan with the Cullen-Dehnen switch (ALPHA its maximum)", rule="in 0,1,2,3,4"),
    _V("alpha", "real", 0.0, "artificial viscosity alpha", rule=">= 0"),
    _V("beta", "real", 0.0, "artificial viscosity beta", rule=">= 0"),
    _V("eta2", "real", 0.0, "artificial viscosity eta^2", rule=">= 0"),
    _V("ngr", "int", 1, "gravity: 0 none, 1 fixed box, 2 particle extent, 21, 90-99, 290-299, 398",
       rule=">= 0", note=_NGR_NOTE),
    _V("xgrmin", "real", -2.0, "gravity box for NGR = 1, lower x [length]"),
    _V("xgrmax", "real", 2.0, "gravity box for NGR = 1, upper x [length]"),
    _V("ygrmin", "real", -2.0, "gravity box for NGR = 1, lower y [length]"),
    _V("ygrmax", "real", 2.0, "gravity box for NGR = 1, upper y [length]"),
    _V("zgrmin", "real", -2.0, "gravity box for NGR = 1, lower z [length]"),
    _V("zgrmax", "real", 2.0, "gravity box for NGR = 1, upper z [length]"),
    _V("xgrlim", "real", 0.0, "limit box half-width in x for NGR = 21, 9x, 29x, 398 [length]"),
    _V("ygrlim", "real", 0.0, "limit box half-width in y for NGR = 21, 9x, 29x, 398 [length]"),
    _V("zgrlim", "real", 0.0, "limit box half-width in z for NGR = 21, 9x, 29x, 398 [length]"),
    _V("hmin", "real", -1.0, "lower clamp on h [length]; <= 0 switches it off"),
    _V("hmax", "real", -1.0, "upper clamp on h [length]; <= 0 switches it off"),
    _V("nrelax", "int", 0, "0 dynamics, 1 single-star drag, 2 corotating binary relaxation",
       rule="in 0,1,2", setup_rule="in 0,1", setup_rule_for=("1em", "1es")),
    _V("trelax", "real", 0.0, "drag time scale [time] (> 0 when NRELAX >= 1)"),
    _V("sep0", "real", 0.0, "initial (for NRELAX = 2 enforced) binary separation [length]; "
       "hy1, hyq with E0 >= 0: 0 chooses it (the stars start undisturbed)",
       rule=">= 0", setup_rule="> 0", setup_rule_for=_ORBIT_FIXED, setups=BINARY_SETUPS),
    _V("qdar", "real", 1.0, "mass ratio q = M2/M1 (<= 1)", setup_rule="in (0, 1]",
       setup_rule_for=QBINARY_SETUPS, setups=QBINARY_SETUPS + ("2iq", "hyq")),
    _V("amns", "real", 1.0, "mass of the (primary) star [mass]", rule="> 0", new_run_only=True,
       setups=_NEW_STAR),
    _V("rns", "real", 1.0, "radius of the (primary) star [length]", rule="> 0",
       new_run_only=True, setups=_NEW_STAR),
    _V("rp", "real", 0.0, "periastron distance of the hyperbolic setups [length]", rule=">= 0",
       setups=HYPERBOLIC_SETUPS),
    _V("vpeak", "real", 0.0, "relative speed at infinity of the hyperbolic setups [length/time] "
       "(0 with E0 >= 0)", rule=">= 0", setups=HYPERBOLIC_SETUPS),
    _V("treloff", "real", 1.0e30, "time at which relaxation is switched off [time]"),
    _V("ngravrad", "int", 0, "1: radiation reaction on (while NRELAX = 0)", rule="in 0,1"),
    _V("sol", "real", 1000.0, "speed of light [length/time]", rule="> 0"),
    _V("ngrav", "int", 64, "gravity-grid nodes per dimension that carry mass (the FFT grid is "
       "2 NGRAV, zero padded)", rule="even >= 8", origin=_S),
    _V("nnmax", "int", 200, "neighbour-list cap", rule=">= 3", origin=_S),
    _V("nitch", "int", 25, "iterations between `restart.sph` checkpoints", rule=">= 1", origin=_S),
    _V("dumpbytes", "int", 4, "real size in dumps: 4 = the legacy layout, 8 = exact restarts",
       rule="in 4,8", origin=_S),
    _V("gravself", "int", 1, "1: remove each particle's interaction with its own mesh cloud "
       "(see Differences); 0: as the original", rule="in 0,1", origin=_S),
    _V("checkmin", "real", 0.0, "also write `restart.sph` every CHECKMIN wall-clock minutes "
       "(0: off)", rule=">= 0", origin=_S),
    _V("ndensplot", "int", 0, "DENSPLOT grids every NDENSPLOT iterations (0: off)", rule=">= 0",
       origin=_S),
    _V("particleorder", "int", 1, "memory order of the particles: 1 the numbering while it is "
       "local in space (lattice stars: the bits of 0), else a spatial order (slabs, a Morton "
       "curve in each), star by star, renewed every 25 iterations and after each outNNN.sph "
       "(outputs keep the numbering; results move by round-off); 0 the order of the setup or "
       "file (StarCrash 1.0's)", rule="in 0,1", origin=_S),
    _V("nkernel", "int", 0, "smoothing kernel, StarSmasher's numbering: 0 cubic spline "
       "(StarCrash), 1 Wendland C6, 2 Wendland C4; support 2h for all", rule="in 0,1,2",
       origin=_S),
    _V("cn", "real", 0.6, "Courant factor: DT = CN times the shortest particle time scale of TSTEP",
       rule="in (0, 1]", origin=_S),
    _V("ngradh", "int", 0, "hydrodynamics: 0 StarCrash 1.0 (h by ADJUST, no grad-h terms), "
       "1 variational grad-h SPH (h and rho solved together, Omega terms)", rule="in 0,1",
       origin=_S),
    _V("neos", "int", 0, "equation of state, StarSmasher's numbering: 0 the polytropic/entropy EOS "
       "P = A rho^GAM (StarCrash), 1 ideal gas + radiation pressure (needs NINTVAR = 2)",
       rule="in 0,1", origin=_S),
    _V("nintvar", "int", 1, "evolved thermal variable, StarSmasher's numbering: 1 the entropic "
       "variable A, 2 the specific internal energy u (needs NGRADH = 1)", rule="in 1,2",
       origin=_S),
    _V("meanmu", "real", 0.62, "NEOS = 1: mean molecular weight of the stars of the polytropic "
       "setups and of Python-built particles (0.62: ionised gas of X = 0.7, Z = 0.02)",
       rule="> 0", origin=_S),
    _V("munit", "real", 1.9891e33, "the code's mass unit [g] (G = 1): used by NEOS = 1 and the "
       "physical values of the reports", rule="> 0", origin=_S),
    _V("runit", "real", 6.9599e10, "the code's length unit [cm] (G = 1): used by NEOS = 1 and "
       "the physical values of the reports", rule="> 0", origin=_S),
    _V("profilefile", "str", "", "INAME 'erg': the MESA profile (profileN.data) of the star, "
       "a path relative to the run folder", setups=("erg",), origin=_S, length=256),
    _V("stellarevolutioncodetype", "int", 1, "INAME 'erg': the code that wrote PROFILEFILE; "
       "1 = MESA (the only one read)", rule="in 1", setups=("erg",), origin=_S),
    _V("densityexponent", "real", 0.5, "INAME 'erg': the particles' number density follows "
       "rho^DENSITYEXPONENT, their masses rho^(1-DENSITYEXPONENT): 1 equal masses, 0.5 resolves "
       "the envelope (see Setups)", rule="in (0, 1]", setups=("erg",), origin=_S),
    _V("mco", "real", 0.0, "INAME 'erg': mass of a softened point mass that replaces the "
       "star's core [MUNIT] (StarSmasher's name; 0: none)", rule=">= 0", setups=("erg",),
       origin=_S),
    _V("hco", "real", 0.0, "INAME 'erg': softening length of the core point mass [RUNIT] "
       "(StarSmasher's name; the kernel's support is 2 HCO)", rule=">= 0", setups=("erg",),
       origin=_S),
    _V("e0", "real", -1.0, "hy1, hyq: eccentricity of the relative orbit (StarSmasher's name); "
       ">= 0: the Kepler orbit of periastron RP and eccentricity E0 (< 1 bound, 1 parabolic, "
       "> 1 hyperbolic); < 0: the hyperbola of RP and VPEAK (StarCrash 1.0)",
       setups=HYPERBOLIC_SETUPS, origin=_S),
    _V("iname", "str", None, "the setup, a three-letter code (spec §9.13)", rule="one of KNOWN",
       group="initt", length=3),
)

#: The rules that involve several variables (code in both readers), name: what it demands.
CROSS_RULES: dict[str, str] = {
    "nnopt_below_nnmax": "NNOPT < NNMAX",
    "grid_box_ordered": "NGR = 1: XGRMAX > XGRMIN, YGRMAX > YGRMIN, ZGRMAX > ZGRMIN",
    "grid_limits_positive": "NGR = 21, 90-99, 290-299, 398: XGRLIM, YGRLIM, ZGRLIM > 0",
    "hmax_not_below_hmin": "HMIN > 0 and HMAX > 0: HMAX >= HMIN",
    "trelax_when_relaxing": "NRELAX >= 1: TRELAX > 0",
    "nnopt_above_self_count": "NGRADH = 1: NNOPT > (32 pi/3) w(0), what the particle itself adds "
                              "to the kernel-weighted neighbour number (4 pi/3)(2h)^3 n that h is "
                              "solved for: 10.67 cubic spline, 28.44 Wendland C6, 20.63 C4",
    "nintvar_needs_gradh": "NINTVAR = 2: NGRADH = 1 (the energy equation of the variational "
                           "formulation)",
    "neos_needs_nintvar": "NEOS = 1: NINTVAR = 2 (gas + radiation has no entropic variable A "
                          "with P = A rho^GAM)",
    "hco_with_mco": "MCO > 0: HCO > 0",
    "mco_needs_gradh": "MCO > 0: NGRADH = 1 and NGR > 0 (the point masses move with the "
                       "kick-drift-kick of NGRADH = 1 and act by gravity)",
    "encounter_orbit": "INAME hy1, hyq: RP > 0, and E0 < 0 (StarCrash 1.0's hyperbola): SEP0 > 0 "
                       "and VPEAK > 0; E0 >= 0 (the Kepler orbit of RP and E0): VPEAK = 0",
    "memory": "the particles (a new run: N/4 at least) and the gravity grid fit MemAvailable",
    "nnopt_below_restart_n": "a restart: NNOPT < the N of restart.sph (checked where the dump "
                             "is read: driver.prepare, dump_io's restart read)",
}

#: The order of the checks of :func:`starcrash.inputs.validate` and ``params.check_input``:
#: a variable name is its rule, ``NAME@setup`` its setup rule, the others are CROSS_RULES
#: (``nnopt_below_restart_n`` runs in the drivers, between the two validations).
CHECK_ORDER: tuple[str, ...] = (
    "tf", "gam", "n", "nnmax", "nnopt", "nnopt_below_nnmax", "nav", "alpha", "beta", "eta2",
    "ngr", "grid_box_ordered", "grid_limits_positive", "hmax_not_below_hmin", "nrelax",
    "trelax_when_relaxing", "sep0", "rp", "vpeak", "amns", "rns", "ngravrad", "sol", "ngrav",
    "nitch", "dumpbytes", "gravself", "checkmin", "ndensplot", "particleorder", "nkernel", "cn",
    "ngradh", "nnopt_above_self_count", "neos", "nintvar", "meanmu", "munit", "runit",
    "nintvar_needs_gradh", "neos_needs_nintvar", "stellarevolutioncodetype", "densityexponent",
    "mco", "hco", "hco_with_mco", "mco_needs_gradh", "memory",
    "sep0@setup", "encounter_orbit", "qdar@setup", "gam@setup", "nrelax@setup",
)


# ---------------------------------------------------------------------------------------------
# The formulation of a run (NGRADH, NKERNEL, NAV): names for the logs, the grad-h self count
# ---------------------------------------------------------------------------------------------

#: NGRADH: the hydrodynamic formulation, as the run logs and ``starcrash info`` name it.
NGRADH_NAMES: dict[int, str] = {0: "StarCrash 1.0", 1: "variational grad-h SPH"}
#: NKERNEL: the smoothing kernel (StarSmasher's numbering, support 2h for all).
KERNEL_NAMES: dict[int, str] = {0: "cubic spline", 1: "Wendland C6", 2: "Wendland C4"}
#: NAV: the artificial viscosity.
NAV_NAMES: dict[int, str] = {0: "no AV", 1: "Balsara AV", 2: "Monaghan AV",
                             3: "Hernquist-Katz AV", 4: "Cullen-Dehnen AV switch"}

#: NKERNEL: (32 pi/3) w(0) (dimensionless), what the particle itself adds to the kernel-weighted
#: neighbour number (4 pi/3)(2h)^3 sum_j W(r_ij, h) that NGRADH = 1 solves h for, with
#: W(r, h) = w(r/h)/h^3: the spline's w(0) = 1/pi gives 32/3; Wendland C6 1365/(512 pi) gives
#: 1365/48; C4 495/(256 pi) gives 165/8 (Dehnen & Aly 2012, Table 1; fortran/kernel_wendland.inc;
#: tests/test_variables.py checks them against the core's kernels). Written as one exact
#: division each, so that Python and Fortran hold the same double. NNOPT must exceed it (cross
#: rule nnopt_above_self_count).
GRADH_SELF_COUNT: dict[int, float] = {0: 32.0 / 3.0, 1: 1365.0 / 48.0, 2: 165.0 / 8.0}
#: GRADH_SELF_COUNT as the messages show it: rounded half up to two decimals (no integer lies
#: between a value and its text, so "NNOPT > text" is the rule for an integer NNOPT).
GRADH_SELF_TEXT: dict[int, str] = {k: f"{math.floor(v * 100.0 + 0.5) / 100.0:.2f}"
                                   for k, v in GRADH_SELF_COUNT.items()}


def formulation(ngradh: int, nkernel: int, nav: int) -> str:
    """The formulation of a run in words, as both run logs print it after ``formulation: ``.

    E.g. ``variational grad-h SPH (NGRADH=1), Wendland C4 kernel (NKERNEL=2), Cullen-Dehnen AV
    switch (NAV=4)``; a value outside the table reads ``unknown``.
    """
    def name(table: dict[int, str], value: int, suffix: str = "") -> str:
        return table[value] + suffix if value in table else "unknown"

    return (f"{name(NGRADH_NAMES, ngradh)} (NGRADH={ngradh}), "
            f"{name(KERNEL_NAMES, nkernel, ' kernel')} (NKERNEL={nkernel}), "
            f"{name(NAV_NAMES, nav)} (NAV={nav})")


def by_name(name: str) -> Variable:
    """The variable ``name`` (lower case)."""
    for v in VARIABLES:
        if v.name == name:
            return v
    raise KeyError(name)


def check_sequence() -> list[str]:
    """Every check in the order it runs: CHECK_ORDER, then the unlisted rules in table order."""
    seq = [c for c in CHECK_ORDER if c != "nnopt_below_restart_n"]
    inputs = [v for v in VARIABLES if v.group == "input"]
    seq += [v.name for v in inputs if v.rule and v.name not in CHECK_ORDER]
    seq += [f"{v.name}@setup" for v in inputs if v.setup_rule and f"{v.name}@setup" not in seq]
    return seq


# ---------------------------------------------------------------------------------------------
# Outputs: the Fortran includes (build time) and the README table
# ---------------------------------------------------------------------------------------------

_OPS = {">": 1, ">=": 2, "in": 3, "interval": 4, "even>=": 5}


def _f_real(x: float) -> str:
    """A Fortran real(dp) literal that reads back as exactly ``x``."""
    r = repr(float(x))
    if "e" in r:
        mant, exp = r.split("e")
        if "." not in mant:
            mant += ".0"
        return f"{mant}e{int(exp)}_dp"
    return f"{r}_dp"


def _f_str(s: str) -> str:
    """A Fortran character literal."""
    return "'" + s.replace("'", "''") + "'"


def _f_array(decl: str, name: str, items: list[str], per_line: int = 6) -> str:
    """A Fortran array declaration ``decl :: name(n) = [type :: items]`` over several lines."""
    rows = [", ".join(items[i:i + per_line]) for i in range(0, len(items), per_line)]
    body = ", &\n       ".join(rows)
    return f"  {decl} :: {name}({len(items)}) = [{decl.split(',')[0]} :: &\n       {body}]\n"


def _f_indexed(name: str, table: dict[int, str] | dict[int, float]) -> str:
    """A Fortran parameter array ``name(0:n-1)`` of a table with the keys 0..n-1 (the
    formulation's names and self counts), character or real(dp)."""
    keys = sorted(table)
    if keys != list(range(len(keys))):
        raise ValueError(f"{name}: the keys must be 0..n-1, got {keys}")
    vals = [table[k] for k in keys]
    if all(isinstance(v, str) for v in vals):
        width = max(len(str(v)) for v in vals)
        decl, items = f"character(len={width})", [_f_str(str(v)) for v in vals]
    else:
        decl, items = "real(dp)", [_f_real(float(v)) for v in vals]
    return (f"  {decl}, parameter, public :: {name}(0:{len(vals) - 1}) = [{decl} :: &\n"
            f"       {', '.join(items)}]\n")


def _rule_arrays(rules: list[Rule | None], prefix: str) -> str:
    """The arrays PREFIX_op, _lo, _hi, _text of one rule per variable (op 0: no rule)."""
    ops = [str(_OPS[r.op]) if r else "0" for r in rules]
    lo = [_f_real(r.bound) if r else "0.0_dp" for r in rules]
    hi = [_f_real(r.upper) if r else "0.0_dp" for r in rules]
    txt = [r.text if r else "" for r in rules]
    width = max(1, max(len(t) for t in txt))
    out = _f_array("integer, parameter, public", f"{prefix}_op", ops, 13)
    out += _f_array("real(dp), parameter, public", f"{prefix}_lo", lo, 5)
    out += _f_array("real(dp), parameter, public", f"{prefix}_hi", hi, 5)
    out += _f_array(f"character(len={width}), parameter, public", f"{prefix}_text",
                    [_f_str(t) for t in txt], 6)
    return out


def fortran_includes() -> dict[str, str]:
    """{file name: text} of the Fortran includes of module params (see the module docstring)."""
    head = ("! GENERATED at build time by python/starcrash/variables.py (meson.build input_table);"
            "\n! do not edit: edit the table there.\n")
    inp = [v for v in VARIABLES if v.group == "input"]
    initt = [v for v in VARIABLES if v.group == "initt"]
    nv = len(inp)
    decl = [head, "  ! --- the variables of &INPUT and &INITT, with their defaults ---\n"]
    for v in inp + initt:
        if v.type == "real":
            init = _f_real(v.default if v.default is not None else v.initial)
            decl.append(f"  real(dp), public :: {v.fname} = {init}   !< {v.doc}\n")
        elif v.type == "int":
            init = str(int(v.default if v.default is not None else v.initial))
            decl.append(f"  integer, public :: {v.fname} = {init}   !< {v.doc}\n")
        else:
            init = _f_str(str(v.default or " " * v.length))
            decl.append(f"  character(len={v.length}), public :: {v.fname} = {init}   !< "
                        f"{v.doc}\n")
    decl.append("\n  ! --- the table: names (lower case), types ('I', 'R'), required, rules ---\n")
    width = max(len(v.name) for v in inp)
    decl.append(f"  integer, parameter, public :: input_nvar = {nv}\n")
    decl.append(_f_array(f"character(len={width}), parameter, public", "input_name",
                         [_f_str(v.name) for v in inp], 8))
    code = {"int": "I", "real": "R", "str": "S"}
    decl.append(f"  character(len={nv}), parameter, public :: input_type = "
                f"'{''.join(code[v.type] for v in inp)}'\n")
    decl.append(_f_array("logical, parameter, public", "input_required",
                         [".true." if v.required else ".false." for v in inp], 10))
    decl.append(_f_array("logical, parameter, public", "input_new_run_only",
                         [".true." if v.new_run_only else ".false." for v in inp], 10))
    nw = max(1, max(len(v.note) for v in inp))
    decl.append(_f_array(f"character(len={nw}), parameter, public", "input_note",
                         [_f_str(v.note) for v in inp], 3))
    decl.append(_rule_arrays([v.parsed for v in inp], "input_rule"))
    decl.append(_rule_arrays([v.parsed_setup for v in inp], "input_setup_rule"))
    setups = [" ".join(v.setup_rule_for) for v in inp]
    sw = max(1, max(len(s) for s in setups))
    decl.append(_f_array(f"character(len={sw}), parameter, public", "input_setup_rule_for",
                         [_f_str(s) for s in setups], 2))
    seq = check_sequence()
    cw = max(len(c) for c in seq)
    decl.append(f"  integer, parameter, public :: input_ncheck = {len(seq)}\n")
    decl.append(_f_array(f"character(len={cw}), parameter, public", "input_check",
                         [_f_str(c) for c in seq], 5))
    decl.append(_f_array("character(len=3), parameter, public", "known_inames",
                         [_f_str(c) for c in KNOWN_INAMES], 12))
    decl.append(_f_array(f"character(len={max(len(c) for c in CROSS_RULES)}), parameter, "
                         f"public", "cross_rules", [_f_str(c) for c in CROSS_RULES], 3))
    decl.append("\n  ! --- the formulation (NGRADH, NKERNEL, NAV): names, grad-h self count ---\n")
    decl.append(_f_indexed("ngradh_names", NGRADH_NAMES))
    decl.append(_f_indexed("kernel_names", KERNEL_NAMES))
    decl.append(_f_indexed("nav_names", NAV_NAMES))
    decl.append(_f_indexed("gradh_self_count", GRADH_SELF_COUNT))
    decl.append(_f_indexed("gradh_self_text", GRADH_SELF_TEXT))

    names = [v.name for v in inp]
    nml = [head, "    namelist /input/ " + ", &\n         ".join(
        ", ".join(names[i:i + 10]) for i in range(0, nv, 10)) + "\n"]

    procs = [head, "  !> &INPUT variable k (input_name(k)) as a real (an integer exactly).\n",
             "  real(dp) function input_value(k) result(v)\n",
             "    integer, intent(in) :: k\n", "    select case (k)\n"]
    for k, v in enumerate(inp, 1):
        if v.type == "str":
            continue   # no numeric value (the rules and the finiteness check skip 'S')
        conv = f"real({v.fname}, dp)" if v.type == "int" else v.fname
        procs.append(f"    case ({k}); v = {conv}\n")
    procs += ["    case default; v = 0\n", "    end select\n", "  end function input_value\n"]
    return {"input_table.inc": "".join(decl), "input_namelist.inc": "".join(nml),
            "input_procs.inc": "".join(procs)}


def readme_table() -> str:
    """The Markdown table of the run-time settings StarCrash 1.0 fixed at compile time."""
    rows = ["| variable | default | allowed | meaning |", "|---|---|---|---|"]
    for v in VARIABLES:
        if v.origin != _S:
            continue
        default = v.default if v.type != "real" else f"{v.default:g}"
        if v.type == "str":
            default = "(blank)" if not v.default else f"'{v.default}'"
        allowed = v.rule or ""
        if allowed.startswith("in ") and not allowed.startswith("in ("):
            allowed = "one of " + allowed[3:].replace(",", ", ")
        rows.append(f"| `{v.name.upper()}` | {default} | {allowed} | {v.doc} |")
    return "\n".join(rows) + "\n"


def _main(argv: list[str]) -> int:
    """``variables.py OUTDIR``: write the Fortran includes into OUTDIR."""
    if len(argv) != 2:
        sys.stderr.write("usage: variables.py OUTDIR\n")
        return 2
    for name, text in fortran_includes().items():
        with open(os.path.join(argv[1], name), "w", encoding="utf-8") as fh:
            fh.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv))
