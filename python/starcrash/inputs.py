"""Run input files of StarCrash: ``sph.input`` (&INPUT, spec §1.3) and ``sph.init`` (&INITT, §1.4).

The legacy files look like ::

     &INPUT
     TF= 10.0 ,
     ...
     &END

gfortran reads them unchanged. Here they are parsed by a small reader of the flat namelists
StarCrash uses (:func:`read_namelist_file`), with exactly the rules that ``starcrash.x`` applies
before its own namelist read, so that both entry points refuse the same files with the same
one-line messages. Variable names are case-insensitive and reported in upper case in error
messages. Besides the 32 variables of the original, &INPUT accepts five optional run-time
settings that StarCrash 1.0 fixed at compile time (spec §1.5): NGRAV (gravity grid, default 64),
NNMAX (neighbour-list cap, 200), NITCH (checkpoint interval in iterations, 25), DUMPBYTES (REAL
size of dumps, 4 or 8; default 4) and GRAVSELF (1: remove each particle's interaction with its own
mesh cloud; default 1).

The variables, their types, defaults and single-variable rules are the one table of
:mod:`starcrash.variables`, which ``starcrash.x`` is built from too; the rules that involve
several variables are the named :data:`starcrash.variables.CROSS_RULES`, implemented here in
``_CROSS_CHECKS`` and in ``params.check_input`` (fortran/params.f90) with the same words.

Every problem raises :class:`InputError` (a ``ValueError``) with one line naming the file, the
variable and the allowed values, e.g. ``sph.input: NNOPT=300 must be < NNMAX=200``. A new run
is also refused when its particle count cannot fit in memory, and :func:`read_init` checks that
the files a setup reads (pos.sph, pos2.sph, axes1.sph, axes2.sph) exist and are well formed.
"""

from __future__ import annotations

import math
import numbers
import os
import re
from collections.abc import Callable
from dataclasses import field, fields, make_dataclass
from typing import Any, Union

from . import variables as _table
from .io import PosError, atomic_write_bytes, read_pos

PathLike = Union[str, "os.PathLike[str]"]

__all__ = [
    "BUILT_INAMES",
    "EXTRA_VARIABLES",
    "INPUT_VARIABLES",
    "KNOWN_INAMES",
    "REQUIRED_VARIABLES",
    "SETUP_FILES",
    "InputError",
    "RunInput",
    "check_setup_files",
    "format_gbytes",
    "mem_available_bytes",
    "read_init",
    "read_input",
    "read_namelist_file",
    "run_memory_bytes",
    "validate",
    "validate_iname",
    "write_init",
    "write_input",
]


class InputError(ValueError):
    """Bad run input; the message is one line naming the file and the variable."""


#: The twelve setups of spec §1.4 / §9.13, and erg (a star from a MESA profile, StarSmasher's code).
KNOWN_INAMES: tuple[str, ...] = _table.KNOWN_INAMES
#: Setups this version of starcrash can build.
BUILT_INAMES: tuple[str, ...] = KNOWN_INAMES

_INPUT_TABLE = tuple(v for v in _table.VARIABLES if v.group == "input")
#: The 32 variables of the original &INPUT, in the original order (spec §1.3).
INPUT_VARIABLES: tuple[str, ...] = tuple(v.name for v in _INPUT_TABLE if v.origin == "1.0")
#: The optional run-time settings added by starcrash (spec §1.5).
EXTRA_VARIABLES: tuple[str, ...] = tuple(v.name for v in _INPUT_TABLE if v.origin != "1.0")
#: Variables that have no sensible default and must be present in sph.input.
REQUIRED_VARIABLES: tuple[str, ...] = tuple(v.name for v in _INPUT_TABLE if v.required)

_INT_VARIABLES = frozenset(v.name for v in _INPUT_TABLE if v.type == "int")
_STR_VARIABLES = frozenset(v.name for v in _INPUT_TABLE if v.type == "str")

#: Files each setup reads from the run folder (spec §9.7-9.10), checked by :func:`read_init`.
SETUP_FILES: dict[str, tuple[str, ...]] = {
    "2cr": ("pos.sph",),
    "2qr": ("pos.sph", "pos2.sph"),
    "2i1": ("pos.sph", "axes1.sph"),
    "2iq": ("pos.sph", "pos2.sph", "axes1.sph", "axes2.sph"),
    "hy1": ("pos.sph",),
    "hyq": ("pos.sph", "pos2.sph"),
}

# Memory guard (the same numbers as fortran/parallel.f90): every MPI rank holds all particles,
# and needs at least this much (lower bounds measured with gfortran 12, so that only a run
# that surely cannot fit is refused). A new run has at least N/4 particles (the lattice
# setups keep about N/2).
_BYTES_PER_PARTICLE = 300
_BYTES_PER_NEIGHBOUR = 4
_BYTES_PER_FFT_CELL = 4


def mem_available_bytes() -> int:
    """MemAvailable of /proc/meminfo in bytes, or -1 where it cannot be read."""
    try:
        with open("/proc/meminfo", encoding="ascii", errors="replace") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return -1


def run_memory_bytes(npart: int, nnopt: int, ngrav: int, with_gravity: bool) -> int:
    """Lower bound of the bytes one MPI rank needs for ``npart`` particles (and the FFT grid)."""
    need = npart * (_BYTES_PER_PARTICLE + _BYTES_PER_NEIGHBOUR * max(nnopt, 0))
    if with_gravity:
        need += _BYTES_PER_FFT_CELL * (2 * max(ngrav, 0)) ** 3
    return need


def format_gbytes(nbytes: int) -> str:
    """Bytes as '12.3 GB' (decimal units), as starcrash.x prints them."""
    return f"{nbytes / 1e9:.1f} GB"


_RUNINPUT_DOC = """All variables of &INPUT (spec §1.3) plus the run-time settings of spec §1.5.

    Code units (G = 1). A dataclass made from the table :data:`starcrash.variables.VARIABLES`
    (keyword arguments only, in namelist order; ``int`` or ``float`` fields). TF, GAM, N and
    NNOPT are required (no default). The other defaults are those of the table (and so of the
    Fortran module ``params``) and make the variable inert: no dumps (DTOUT = 0), no artificial
    viscosity, NGR = 1 with a +-2 box, no h clamps (HMIN = HMAX = -1, a value <= 0 switches a
    clamp off), no relaxation, relaxation never switched off (TRELOFF = 1e30), no radiation
    reaction, SOL = 1000, unit mass and radius (AMNS = RNS = 1), QDAR = 1.

    Fields (name: description):

""" + "".join(f"    * ``{v.name}``: {v.doc}\n" for v in _INPUT_TABLE)


def _as_dict(self: Any) -> dict[str, Any]:
    """All variables as a {lower-case name: value} dict in namelist order."""
    return {f.name: getattr(self, f.name) for f in fields(self)}


def _runinput_field(v: _table.Variable) -> tuple[str, type, Any]:
    """The (name, type, field) of RunInput for one row of the table."""
    typ: type = {"int": int, "real": float, "str": str}[v.type]
    if v.required:
        return (v.name, typ, field(metadata={"doc": v.doc}))
    value = typ(v.default)
    return (v.name, typ, field(default=value, metadata={"doc": v.doc}))


RunInput = make_dataclass("RunInput", [_runinput_field(v) for v in _INPUT_TABLE], kw_only=True,
                          namespace={"__doc__": _RUNINPUT_DOC, "as_dict": _as_dict,
                                     "__module__": __name__})


_DEFAULTS: dict[str, Any] = {
    f.name: f.default for f in fields(RunInput) if f.name not in REQUIRED_VARIABLES
}

#: Message for a group without its terminator (the wording of gfortran).
_EOF_MSG = "malformed namelist file: End-of-file reached before end of namelist."
_NAME_RE = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")
_INT_RE = re.compile(r"[+-]?[0-9]+\Z")
_REAL_RE = re.compile(r"[+-]?([0-9]+\.[0-9]*|\.[0-9]+|[0-9]+)([eEdD][+-]?[0-9]+)?\Z")
_NONFINITE_RE = re.compile(r"[+-]?(nan|inf|infinity)\Z", re.IGNORECASE)
_LOGICAL_RE = re.compile(r"(\.?[tf]\.?|\.(true|false)\.|true|false)\Z", re.IGNORECASE)
_REPEAT_RE = re.compile(r"([0-9]+)\*(.*)\Z", re.DOTALL)
#: Characters that end an unquoted word of a namelist value.
_WORD_END = frozenset(" \t\r\n\f\v,=/!'\"")


class _Null:
    """A null namelist value (``X= ,``); shown as None."""


_NULL = _Null()


def _word_value(word: str) -> Any:
    """An unquoted namelist value: int, float, bool, or else the word itself as a string.

    The rules (shared with starcrash.x, fortran/input_reader.f90): an optional sign and
    digits is an integer; digits with a '.' and/or an E or D exponent is a real (Fortran's D
    exponent allowed, an overflow is inf); NaN, Inf and Infinity are reals; T, F, .T., .F.,
    .TRUE., .FALSE., TRUE and FALSE are logicals; anything else is a character string.
    """
    if _INT_RE.match(word):
        return int(word)
    if _REAL_RE.match(word) or _NONFINITE_RE.match(word):
        return float(word.replace("d", "e").replace("D", "e"))
    if _LOGICAL_RE.match(word):
        return word.lstrip(".")[:1].lower() == "t"
    return word


def _lex_group(text: str, pos: int, source: str) -> list[tuple[str, str]]:
    """Tokens of a namelist group body from ``pos`` to its terminator (``/``, ``&END``).

    Token kinds: 'word', 'str' (quoted, quotes removed, doubled quotes undone), 'eq', 'comma'.
    Comments run from '!' to the end of the line.
    """
    toks: list[tuple[str, str]] = []
    n = len(text)
    i = pos
    while i < n:
        c = text[i]
        if c in " \t\r\n\f\v":
            i += 1
        elif c == "!":
            j = text.find("\n", i)
            i = n if j < 0 else j + 1
        elif c in "'\"":
            out = []
            j = i + 1
            while True:
                if j >= n:
                    raise InputError(f"{source}: {_EOF_MSG}")
                if text[j] == c:
                    if j + 1 < n and text[j + 1] == c:
                        out.append(c)
                        j += 2
                        continue
                    break
                out.append(text[j])
                j += 1
            toks.append(("str", "".join(out)))
            i = j + 1
        elif c == ",":
            toks.append(("comma", ","))
            i += 1
        elif c == "=":
            toks.append(("eq", "="))
            i += 1
        elif c == "/":
            return toks
        else:
            j = i + 1
            while j < n and text[j] not in _WORD_END:
                j += 1
            word = text[i:j]
            if word.lower() in ("&end", "$end"):
                return toks
            toks.append(("word", word))
            i = j
    raise InputError(f"{source}: {_EOF_MSG}")


def read_namelist_file(path: PathLike, group: str) -> dict[str, Any]:
    """Read namelist group ``group`` from ``path`` and return {lower-case name: value}.

    The flat namelists of StarCrash: ``&NAME`` (or ``$NAME``), then ``VAR= value`` items
    separated by commas or blanks, then ``/``, ``&END`` or ``$END``; '!' starts a comment; text
    before the group (other groups) is skipped. A value is an int, float, bool or str (see
    ``_word_value``; quoted text is a str), a list when several values are given (``r*c``
    repeats c r times), or None for a null value (``X= ,``). Raises :class:`InputError` if the
    file cannot be read, has no such group, ends before the terminator, or is not of this form
    (an '=' without a variable name, a value before the first name, a name that is not an
    identifier, a variable given more than once: gfortran would keep the last value silently).
    """
    p = os.fspath(path)
    try:
        with open(p, encoding="utf-8", errors="replace") as fh:
            text = fh.read()
    except OSError as exc:
        raise InputError(f"{p}: cannot read: {exc.strerror or exc}") from None
    m = re.search(rf"[&$]{re.escape(group)}(?![A-Za-z0-9_])", text, re.IGNORECASE)
    if m is None:
        raise InputError(f"{p}: no &{group.upper()} namelist group found")
    toks = _lex_group(text, m.end(), p)
    out: dict[str, Any] = {}
    name: str | None = None
    items: list[Any] = []

    def finish() -> None:
        if name is None:
            return
        if not items:
            out[name] = None
        elif len(items) == 1:
            out[name] = None if items[0] is _NULL else items[0]
        else:
            out[name] = [None if v is _NULL else v for v in items]

    prev = "eq"
    for k, (kind, val) in enumerate(toks):
        nxt = toks[k + 1][0] if k + 1 < len(toks) else ""
        if kind == "word" and nxt == "eq":
            if not _NAME_RE.match(val):
                raise InputError(f"{p}: malformed namelist file: {val!r} is not a variable name")
            finish()
            name, items = val.lower(), []
            if name in out:
                raise InputError(f"{p}: {name.upper()} is given more than once")
        elif kind == "eq":
            if prev != "word":
                where = f"in the value of {name.upper()}" if name else "before the first variable"
                raise InputError(f"{p}: malformed namelist file: misplaced '=' {where}")
        elif name is None:
            raise InputError(f"{p}: malformed namelist file: {val!r} before the first variable "
                             f"name")
        elif kind == "comma":
            if prev in ("comma", "eq"):
                items.append(_NULL)
        elif kind == "str":
            items.append(val)
        else:
            rm = _REPEAT_RE.match(val)
            if rm:
                count, rest = int(rm.group(1)), rm.group(2)
                items.extend([_word_value(rest) if rest else _NULL] * count)
            else:
                items.append(_word_value(val))
        prev = "word" if (kind == "word" and nxt == "eq") else kind
    finish()
    return out


def _show(value: Any) -> str:
    """A value as it should appear in an error message (numbers plain, strings quoted)."""
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, bool):
        return ".TRUE." if value else ".FALSE."
    if value is None:
        return "None"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        return repr(float(value))
    return repr(value)


def _convert(name: str, value: Any, source: str) -> int | float:
    """Check the type of one value and convert it to the variable's Python type."""
    label = name.upper()
    if isinstance(value, list):
        raise InputError(f"{source}: {label}={', '.join(_show(v) for v in value)} "
                         f"must be a single value")
    if name in _STR_VARIABLES:
        if not isinstance(value, str):
            raise InputError(f"{source}: {label}={_show(value)} must be a character string")
        return value
    if name in _INT_VARIABLES:
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise InputError(f"{source}: {label}={_show(value)} must be an integer")
        if not -2**31 <= int(value) < 2**31:
            raise InputError(f"{source}: {label}={int(value)} does not fit a 32-bit integer "
                             f"(-2147483648..2147483647)")
        return int(value)
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InputError(f"{source}: {label}={_show(value)} must be a real number")
    return float(value)


def read_input(path: PathLike, check: bool = True) -> RunInput:
    """Read &INPUT from ``path`` (normally ``sph.input``) into a :class:`RunInput`.

    Unknown variables, missing required ones (TF, GAM, N, NNOPT; a null value counts as
    missing), values of the wrong type (a string or logical where a number is needed, a real
    where an integer is needed, several values for one variable) raise :class:`InputError`.
    Integers are accepted for real variables, as Fortran does. Other missing variables take the
    defaults documented in :class:`RunInput`. With ``check`` (the default) the values are also
    checked by :func:`validate` with ``need_polytrope=False``, i.e. everything a restart needs;
    call ``validate(run, source)`` as well before building a new star (N, AMNS, RNS).
    """
    p = os.fspath(path)
    raw = read_namelist_file(p, "input")
    known = set(INPUT_VARIABLES) | set(EXTRA_VARIABLES)
    for name in raw:
        if name not in known:
            raise InputError(f"{p}: unknown variable {name.upper()!r}")
    values = {k: v for k, v in raw.items() if v is not None}
    missing = [v.upper() for v in REQUIRED_VARIABLES if v not in values]
    if missing:
        word = "variable" if len(missing) == 1 else "variables"
        raise InputError(f"{p}: missing required {word} {', '.join(missing)}")
    kwargs: dict[str, Any] = dict(_DEFAULTS)
    for name in INPUT_VARIABLES + EXTRA_VARIABLES:
        if name in values:
            kwargs[name] = _convert(name, values[name], p)
    run = RunInput(**kwargs)
    if check:
        validate(run, p, need_polytrope=False)
    return run


def _fmt_real(value: float) -> str:
    """A real in the style of the reference files: '10.0', '0.01', '-1.5', '1e+30'."""
    return repr(float(value))


def write_input(path: PathLike, run: RunInput, include_defaults: bool = False) -> None:
    """Write ``run`` as sph.input in the legacy layout (`` &INPUT``, `` NAME= value ,``, `` &END``).

    The 32 variables of the original are always written, in their order. The starcrash-only
    settings (NGRAV, NNMAX, NITCH, DUMPBYTES, GRAVSELF) are written only when they differ from
    their defaults, or always with ``include_defaults``, so that a default run stays readable
    by StarCrash 1.0. Reading back gives an equal :class:`RunInput`. Written atomically.
    """
    lines = [" &INPUT"]
    for name in INPUT_VARIABLES + EXTRA_VARIABLES:
        value = getattr(run, name)
        if name in EXTRA_VARIABLES and not include_defaults and value == _DEFAULTS[name]:
            continue
        if name in _STR_VARIABLES:
            text = "'" + str(value).replace("'", "''") + "'"
        else:
            text = str(int(value)) if name in _INT_VARIABLES else _fmt_real(value)
        lines.append(f" {name.upper()}= {text} ,")
    lines.append(" &END")
    atomic_write_bytes(path, ("\n".join(lines) + "\n").encode("ascii"))


def validate_iname(iname: str, source: str, require_built: bool = False) -> str:
    """Check a setup code and return it lower-cased and stripped.

    Raises :class:`InputError` for a code not in :data:`KNOWN_INAMES`, and with
    ``require_built`` also for a known code this version cannot build (not in
    :data:`BUILT_INAMES`).
    """
    if not isinstance(iname, str):
        raise InputError(f"{source}: INAME={_show(iname)} must be a character string")
    code = iname.strip().lower()
    if code not in KNOWN_INAMES:
        raise InputError(f"{source}: unknown INAME {code!r} (known: {', '.join(KNOWN_INAMES)})")
    if require_built and code not in BUILT_INAMES:
        raise InputError(f"{source}: INAME {code!r} is not implemented yet "
                         f"(available: {', '.join(BUILT_INAMES)})")
    return code


def read_init(path: PathLike, check_files: bool = True) -> str:
    """Read INAME from the &INITT group of ``path`` (normally ``sph.init``), lower-cased.

    Raises :class:`InputError` for a missing INAME, another variable in the group, a value that
    is not a string, or a code not in :data:`KNOWN_INAMES`. With ``check_files`` (the default)
    the files the setup reads (:data:`SETUP_FILES`, in the folder of ``path``) must exist: a
    pos.sph / pos2.sph must be readable with a particle count that matches its lines, an
    axes1.sph / axes2.sph must start with three positive axis ratios.
    """
    p = os.fspath(path)
    raw = read_namelist_file(p, "initt")
    for name in raw:
        if name != "iname":
            raise InputError(f"{p}: unknown variable {name.upper()!r} in &INITT (only INAME)")
    if raw.get("iname") is None:
        raise InputError(f"{p}: missing required variable INAME")
    value = raw["iname"]
    if isinstance(value, list):
        raise InputError(f"{p}: INAME={', '.join(_show(v) for v in value)} must be a single "
                         f"value")
    code = validate_iname(value, p)
    if check_files:
        check_setup_files(os.path.dirname(p), code, os.path.basename(p))
    return code


def check_setup_files(folder: PathLike, iname: str, init_name: str = "sph.init") -> None:
    """Check the files setup ``iname`` reads from ``folder`` (:data:`SETUP_FILES`).

    Raises :class:`InputError` naming the file when one is missing, when a pos.sph / pos2.sph
    is malformed (e.g. its header N differs from the number of particle lines, spec §9.11) or
    when an axes file does not start with three positive numbers (format 3E15.7).
    """
    for name in SETUP_FILES.get(iname, ()):
        fpath = os.path.join(os.fspath(folder), name) if os.fspath(folder) else name
        if not os.path.isfile(fpath):
            raise InputError(f"{fpath}: not found (needed by INAME '{iname}' in {init_name})")
        if name.startswith("pos"):
            try:
                read_pos(fpath)
            except PosError as exc:
                raise InputError(str(exc)) from None
        else:
            _check_axes(fpath)


def _check_axes(path: str) -> None:
    """axes1.sph / axes2.sph: the first line holds three axis ratios > 0 (spec §9.9)."""
    try:
        with open(path, encoding="ascii", errors="replace") as fh:
            first = fh.readline()
    except OSError as exc:
        raise InputError(f"{path}: cannot read: {exc.strerror or exc}") from None
    toks = first.split()
    vals: list[float] = []
    for tok in toks:
        try:
            vals.append(float(tok.replace("d", "e").replace("D", "e")))
        except ValueError:
            break
    if len(toks) != 3 or len(vals) != 3:
        raise InputError(f"{path}: line 1 must hold three axis ratios a1 a2 a3")
    if not all(math.isfinite(v) and v > 0 for v in vals):
        raise InputError(f"{path}: the axis ratios must be finite and > 0")


def write_init(path: PathLike, iname: str) -> None:
    """Write sph.init (`` &INITT``, `` INAME='xxx'``, `` &END``) atomically; INAME is checked."""
    code = validate_iname(iname, os.fspath(path))
    atomic_write_bytes(path, f" &INITT\n INAME='{code}'\n &END\n".encode("ascii"))


# ---------------------------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------------------------


def _check_types(run: RunInput, source: str) -> None:
    """Every value of the right type (a RunInput built by hand), every real finite."""
    for name in INPUT_VARIABLES + EXTRA_VARIABLES:
        value = getattr(run, name)
        label = name.upper()
        if name in _STR_VARIABLES:
            if not isinstance(value, str):
                raise InputError(f"{source}: {label}={_show(value)} must be a character string")
        elif name in _INT_VARIABLES:
            if isinstance(value, bool) or not isinstance(value, numbers.Integral):
                raise InputError(f"{source}: {label}={_show(value)} must be an integer")
        else:
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise InputError(f"{source}: {label}={_show(value)} must be a real number")
            if not math.isfinite(float(value)):
                raise InputError(f"{source}: {label}={_show(value)} must be finite")


def _shown(run: RunInput, name: str) -> str:
    """``NAME=value`` as the messages show it (an integer plain, a real as its repr)."""
    value = getattr(run, name)
    return f"{name.upper()}={int(value) if name in _INT_VARIABLES else _show(value)}"


def _rule_problem(run: RunInput, name: str, rule: _table.Rule, suffix: str) -> str | None:
    """The message of a broken single-variable rule of the table (None when it holds)."""
    x = getattr(run, name)
    shown = _shown(run, name)
    if rule.op == ">" and not x > rule.bound:
        return f"{shown} must be > {rule.text}{suffix}"
    if rule.op == ">=" and not x >= rule.bound:
        return f"{shown} must be >= {rule.text}{suffix}"
    if rule.op == "in" and x not in rule.values:
        return f"{shown} not one of {rule.text}{suffix}"
    if rule.op == "interval" and not rule.bound < x <= rule.upper:
        return f"{shown} must be in {rule.text}{suffix}"
    if rule.op == "even>=" and (x < rule.bound or x % 2):
        return f"{shown} must be even and >= {rule.text}{suffix}"
    return None


def _grid_box_ordered(r: RunInput, need_polytrope: bool) -> str | None:
    """Cross rule grid_box_ordered: NGR = 1 needs max > min on every axis."""
    if r.ngr == 1:
        for ax in "xyz":
            lo, hi = getattr(r, f"{ax}grmin"), getattr(r, f"{ax}grmax")
            if not hi > lo:
                return (f"{ax.upper()}GRMAX={_show(hi)} must be > {ax.upper()}GRMIN={_show(lo)} "
                        f"for NGR=1")
    return None


def _grid_limits_positive(r: RunInput, need_polytrope: bool) -> str | None:
    """Cross rule grid_limits_positive: NGR = 21, 90-99, 290-299, 398 need LIM > 0."""
    if r.ngr == 21 or 90 <= r.ngr <= 99 or 290 <= r.ngr <= 299 or r.ngr == 398:
        for ax in "xyz":
            lim = getattr(r, f"{ax}grlim")
            if not lim > 0:
                return f"{ax.upper()}GRLIM={_show(lim)} must be > 0 for NGR={r.ngr}"
    return None


def _memory(r: RunInput, need_polytrope: bool) -> str | None:
    """Cross rule memory: the particles and the gravity grid fit MemAvailable."""
    avail = mem_available_bytes()
    if avail <= 0:
        return None
    if need_polytrope:
        need = run_memory_bytes(r.n // 4, r.nnopt, r.ngrav, r.ngr > 0)
        if need > avail:
            return (f"N={r.n} needs at least {format_gbytes(need)} of memory per MPI rank (with "
                    f"NNOPT={r.nnopt}, NGRAV={r.ngrav}), only {format_gbytes(avail)} is "
                    f"available (MemAvailable)")
    elif r.ngr > 0:
        need = run_memory_bytes(0, r.nnopt, r.ngrav, True)
        if need > avail:
            return (f"NGRAV={r.ngrav} needs at least {format_gbytes(need)} of memory per MPI "
                    f"rank for the gravity grid, only {format_gbytes(avail)} is available "
                    f"(MemAvailable)")
    return None


def _nnopt_above_self_count(r: RunInput, need_polytrope: bool) -> str | None:
    """Cross rule nnopt_above_self_count: with NGRADH = 1, h is solved for the kernel-weighted
    neighbour number (4 pi/3)(2h)^3 sum_j W(r_ij, h) = NNOPT, to which the particle itself adds
    (32 pi/3) w(0) at any h (:data:`starcrash.variables.GRADH_SELF_COUNT`): a smaller NNOPT has
    no solution."""
    if r.ngradh != 1 or r.nkernel not in _table.GRADH_SELF_COUNT:
        return None
    if r.nnopt > _table.GRADH_SELF_COUNT[r.nkernel]:
        return None
    text = _table.GRADH_SELF_TEXT[r.nkernel]
    return (f"NNOPT={r.nnopt} must be > {text} for NGRADH=1 with NKERNEL={r.nkernel} "
            f"({_table.KERNEL_NAMES[r.nkernel]}): the particle alone adds (32 pi/3) w(0) = "
            f"{text} to the neighbour number (4 pi/3)(2h)^3 n that h is solved for")


#: The code of the cross rules that :func:`validate` runs (:data:`starcrash.variables.CROSS_RULES`
#: but ``nnopt_below_restart_n``, which :func:`starcrash.driver.prepare` checks once the dump is
#: read): (run, need_polytrope) -> the message, or None when the rule holds.
_CROSS_CHECKS: dict[str, Callable[[RunInput, bool], str | None]] = {
    "nnopt_below_nnmax": lambda r, _: (f"NNOPT={r.nnopt} must be < NNMAX={r.nnmax}"
                                       if r.nnopt >= r.nnmax else None),
    "grid_box_ordered": _grid_box_ordered,
    "grid_limits_positive": _grid_limits_positive,
    "hmax_not_below_hmin": lambda r, _: (
        f"HMAX={_show(r.hmax)} must be >= HMIN={_show(r.hmin)} (or <= 0 to switch the clamp off)"
        if r.hmin > 0 and r.hmax > 0 and r.hmax < r.hmin else None),
    "trelax_when_relaxing": lambda r, _: (
        f"TRELAX={_show(r.trelax)} must be > 0 when NRELAX={r.nrelax}"
        if r.nrelax >= 1 and not r.trelax > 0 else None),
    "nnopt_above_self_count": _nnopt_above_self_count,
    "nintvar_needs_gradh": lambda r, _: (
        f"NINTVAR={r.nintvar} needs NGRADH=1 (the energy equation of the variational "
        f"formulation); NGRADH={r.ngradh}" if r.nintvar == 2 and r.ngradh != 1 else None),
    "neos_needs_nintvar": lambda r, _: (
        f"NEOS={r.neos} needs NINTVAR=2 (gas + radiation has no entropic variable A with "
        f"P = A rho^GAM); NINTVAR={r.nintvar}" if r.neos == 1 and r.nintvar != 2 else None),
    "hco_with_mco": lambda r, _: (
        f"HCO={_show(r.hco)} must be > 0 when MCO={_show(r.mco)} (the core's softening length)"
        if r.mco > 0 and not r.hco > 0 else None),
    "mco_needs_gradh": lambda r, _: (
        f"MCO={_show(r.mco)} needs NGRADH=1 and NGR > 0 (the point masses move with the "
        f"kick-drift-kick of NGRADH=1 and act by gravity); NGRADH={r.ngradh}, NGR={r.ngr}"
        if r.mco > 0 and (r.ngradh != 1 or r.ngr <= 0) else None),
    "memory": _memory,
}


def _encounter_orbit(r: RunInput, code: str) -> str | None:
    """Cross rule encounter_orbit of the hyperbolic setups: RP > 0; StarCrash 1.0's hyperbola
    (E0 < 0) needs SEP0 > 0 and VPEAK > 0 (the setup rules these replace, same words); the
    Kepler orbit of RP and E0 (E0 >= 0) fixes the speed at infinity, so VPEAK must stay 0
    (SEP0 = 0 lets the setup choose the start)."""
    if code not in _table.HYPERBOLIC_SETUPS:
        return None
    where = f" for INAME {code!r}"
    if r.e0 < 0 and not r.sep0 > 0:
        return f"{_shown(r, 'sep0')} must be > 0{where}"
    if not r.rp > 0:
        return f"{_shown(r, 'rp')} must be > 0{where}"
    if r.e0 < 0 and not r.vpeak > 0:
        return f"{_shown(r, 'vpeak')} must be > 0{where}"
    if r.e0 >= 0 and r.vpeak != 0:
        return (f"{_shown(r, 'vpeak')} must be 0{where} with {_shown(r, 'e0')} (RP and E0 fix "
                f"the orbit and its speed at infinity)")
    return None


#: The cross rules that depend on the setup (run only with an INAME, as the setup rules):
#: (run, setup code) -> the message, or None when the rule holds.
_SETUP_CROSS_CHECKS: dict[str, Callable[[RunInput, str], str | None]] = {
    "encounter_orbit": _encounter_orbit,
}


def validate(run: RunInput, source: str, iname: str | None = None,
             need_polytrope: bool = True) -> None:
    """Check the values of ``run``; raise :class:`InputError` on the first problem.

    ``source`` is the file name used in the message. First every value must have the right
    type and every real must be finite; then the checks run in the order of
    :func:`starcrash.variables.check_sequence`: the single-variable rules of the table
    (:data:`starcrash.variables.VARIABLES`: TF > 0, GAM > 1, NNOPT >= 2, NAV in 0..4, ...; N,
    AMNS, RNS only when ``need_polytrope``, i.e. not for a restart, where N comes from the dump
    and no star is built, spec §9.13), the cross rules (:data:`starcrash.variables.CROSS_RULES`:
    NNOPT < NNMAX, the NGR = 1 box, the limit box of NGR = 21/9x/29x/398, HMAX >= HMIN,
    TRELAX > 0 when relaxing, NNOPT above the particle's own share of the neighbour number
    with NGRADH = 1 (10.67 cubic spline, 28.44 Wendland C6, 20.63 C4), and the memory guard:
    every MPI rank needs at least 300 + 4 NNOPT bytes per particle (a new run has at least N/4
    particles) plus 8 (2 NGRAV)^3 bytes for the gravity grid, against MemAvailable of
    /proc/meminfo), and with ``iname`` the
    setup rules of the table (binaries: SEP0 > 0; 2q*: 0 < QDAR <= 1 and GAM > 4/3) and the
    setup's cross rules (hyperbolic: RP > 0, and SEP0 > 0 with VPEAK > 0 for StarCrash 1.0's
    hyperbola, VPEAK = 0 for the Kepler orbit of E0 >= 0).
    """
    _check_types(run, source)
    code: str | None = None
    for check in _table.check_sequence():
        msg: str | None = None
        if check.endswith("@setup") or check in _SETUP_CROSS_CHECKS:
            if iname is not None and code is None:
                code = validate_iname(iname, source)
            if code is None:
                continue
            if check in _SETUP_CROSS_CHECKS:
                msg = _SETUP_CROSS_CHECKS[check](run, code)
            else:
                v = _table.by_name(check[:-len("@setup")])
                rule = v.parsed_setup
                if rule is not None and code in v.setup_rule_for:
                    msg = _rule_problem(run, v.name, rule, f" for INAME {code!r}")
        elif check in _CROSS_CHECKS:
            msg = _CROSS_CHECKS[check](run, need_polytrope)
        else:
            v = _table.by_name(check)
            rule = v.parsed
            if rule is not None and (need_polytrope or not v.new_run_only):
                msg = _rule_problem(run, v.name, rule, v.note)
        if msg is not None:
            raise InputError(f"{source}: {msg}")
