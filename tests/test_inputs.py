"""Tests of starcrash.inputs: sph.input / sph.init reading, writing and validation."""

from __future__ import annotations

import dataclasses
import re

import pytest

from starcrash import inputs
from starcrash.inputs import InputError, RunInput

FOLDERS = ["1em", "1es", "2cr", "2cs", "dyn1es", "dyn1es_av2", "hy1_ngr2"]
INIT_FOLDERS = {"1em": "1em", "1es": "1es", "2cr": "2cr", "2cs": "2cs", "hy1_ngr2": "hy1"}


# ------------------------------------------------------------------------------ reference files


@pytest.mark.parametrize("folder", FOLDERS)
def test_reference_sph_input(reference_dir, folder):
    path = reference_dir / folder / "sph.input"
    run = inputs.read_input(path)
    inputs.validate(run, str(path))
    assert run.gam == 2.0 and run.nnopt == 48 and run.amns == 1.0 and run.rns == 1.0
    assert run.sol == 1000.0 and run.ngravrad == 0
    # starcrash-only settings are absent from legacy files and take their defaults
    assert (run.ngrav, run.nnmax, run.nitch, run.dumpbytes, run.gravself) == (64, 200, 25, 4, 1)
    assert isinstance(run.n, int) and isinstance(run.tf, float)
    raw = inputs.read_namelist_file(path, "INPUT")
    assert list(raw) == list(inputs.INPUT_VARIABLES)  # all 32, in the original order
    if folder in INIT_FOLDERS:
        inputs.validate(run, str(path), iname=INIT_FOLDERS[folder])


def test_reference_values_1es_and_hy1(reference_dir):
    r = inputs.read_input(reference_dir / "1es" / "sph.input")
    assert (r.tf, r.dtout, r.n, r.ngr, r.nrelax, r.trelax, r.treloff) == \
        (10.0, 1.0, 16000, 1, 1, 1.0, 100.0)
    assert (r.xgrmin, r.xgrmax, r.zgrlim, r.hmin, r.hmax) == (-1.5, 1.5, 1.5, -1.0, 1.0)
    h = inputs.read_input(reference_dir / "hy1_ngr2" / "sph.input")
    assert (h.nav, h.alpha, h.beta, h.eta2, h.ngr, h.sep0, h.rp, h.vpeak) == \
        (2, 0.5, 1.0, 0.01, 2, 3.5, 0.5, 0.3)


@pytest.mark.parametrize("folder", FOLDERS)
def test_write_input_reproduces_reference(reference_dir, tmp_path, folder):
    src = reference_dir / folder / "sph.input"
    run = inputs.read_input(src)
    out = tmp_path / "sph.input"
    inputs.write_input(out, run)
    assert out.read_bytes() == src.read_bytes()
    assert inputs.read_input(out) == run


def test_write_input_extras(tmp_path, reference_dir):
    run = inputs.read_input(reference_dir / "1es" / "sph.input")
    run2 = dataclasses.replace(run, ngrav=128, dumpbytes=8, treloff=1e30)
    out = tmp_path / "sph.input"
    inputs.write_input(out, run2)
    text = out.read_text()
    assert " NGRAV= 128 ,\n DUMPBYTES= 8 ,\n &END\n" in text
    assert " TRELOFF= 1e+30 ," in text and "NNMAX" not in text
    assert inputs.read_input(out) == run2
    inputs.write_input(out, run, include_defaults=True)
    assert " NNMAX= 200 ," in out.read_text() and inputs.read_input(out) == run


@pytest.mark.parametrize("folder,code", sorted(INIT_FOLDERS.items()))
def test_reference_sph_init(reference_dir, tmp_path, folder, code):
    src = reference_dir / folder / "sph.init"
    assert inputs.read_init(src) == code
    out = tmp_path / "sph.init"
    inputs.write_init(out, code)
    assert out.read_bytes() == src.read_bytes()


# ------------------------------------------------------------------------------ namelist syntax


def test_namelist_terminators(tmp_path):
    p = tmp_path / "sph.input"
    for text in ("&input tf=1.5, gam=2, n=10, nnopt=20 /\n",
                 " &INPUT\n TF= 1.5 ,\n GAM= 2 ,\n N= 10 ,\n NNOPT= 20 ,\n &end\n",
                 " $INPUT\n TF= 1.5 , GAM= 2.0 , N= 10 , NNOPT= 20\n $END\n",
                 " &OTHER\n X= 1 ,\n &END\n &INPUT\n TF=1.5 GAM=2 N=10 NNOPT=20 ! c\n /\n"):
        p.write_text(text)
        r = inputs.read_input(p)
        assert (r.tf, r.gam, r.n, r.nnopt) == (1.5, 2.0, 10, 20)
        assert isinstance(r.gam, float)
    d = inputs.read_namelist_file(p, "other")
    assert d == {"x": 1}


def test_defaults_for_missing_optional(tmp_path):
    p = tmp_path / "sph.input"
    p.write_text(" &INPUT\n TF= 2.0 ,\n GAM= 1.6667 ,\n N= 1000 ,\n NNOPT= 64 ,\n &END\n")
    r = inputs.read_input(p)
    assert r == RunInput(tf=2.0, gam=1.6667, n=1000, nnopt=64)
    assert (r.dtout, r.nav, r.ngr, r.hmin, r.hmax, r.nrelax, r.treloff, r.sol) == \
        (0.0, 0, 1, -1.0, -1.0, 0, 1e30, 1000.0)
    assert (r.xgrmin, r.xgrmax, r.qdar, r.amns, r.rns) == (-2.0, 2.0, 1.0, 1.0, 1.0)


# ------------------------------------------------------------------------------ bad namelists

BASE = (" &INPUT\n TF= 10.0 ,\n DTOUT= 1.0 ,\n GAM= 2.0 ,\n N= 16000 ,\n NNOPT= 48 ,\n"
        " NAV= 0 ,\n NGR= 1 ,\n XGRMIN= -1.5 ,\n XGRMAX= 1.5 ,\n NRELAX= 1 ,\n TRELAX= 1.0 ,\n"
        " &END\n")


def _edit(**changes: str | None) -> str:
    """BASE with `` NAME= value ,`` lines replaced, removed (None) or appended."""
    text = BASE
    for name, value in changes.items():
        pat = re.compile(rf"^ {name.upper()}= .* ,\n", re.MULTILINE)
        new = "" if value is None else f" {name.upper()}= {value} ,\n"
        if pat.search(text):
            text = pat.sub(new, text)
        else:
            text = text.replace(" &END\n", new + " &END\n")
    return text


KNOWN = "1em, 1es, 2cs, 2cm, 2cr, 2qs, 2qm, 2qr, 2i1, 2iq, hy1, hyq, erg"
NGR_MSG = ("NGR=-1 must be >= 0 (0, 1, 2, 21, 90-99, 290-299, 398; other values > 1 behave "
           "like 2)")
HMAX_MSG = "HMAX=0.5 must be >= HMIN=1.0 (or <= 0 to switch the clamp off)"
EOF_MSG = "malformed namelist file: End-of-file reached before end of namelist."

BAD_INPUTS = [
    (_edit(nnopt="300"), "NNOPT=300 must be < NNMAX=200"),
    (_edit(nnmax="40"), "NNOPT=48 must be < NNMAX=40"),
    (_edit(nnopt="1"), "NNOPT=1 must be >= 2 (the particle itself is counted)"),
    (_edit(foo="1"), "unknown variable 'FOO'"),
    (_edit(gam="1.0"), "GAM=1.0 must be > 1"),
    (_edit(xgrmin="1", xgrmax="-1"), "XGRMAX=-1.0 must be > XGRMIN=1.0 for NGR=1"),
    (_edit(nav="7"), "NAV=7 not one of 0,1,2,3,4"),
    (_edit(ngr="-1"), NGR_MSG),
    (_edit(ngr="21"), "XGRLIM=0.0 must be > 0 for NGR=21"),
    (_edit(ngr="295", xgrlim="2", ygrlim="2", zgrlim="-1"),
     "ZGRLIM=-1.0 must be > 0 for NGR=295"),
    (_edit(nrelax="3"), "NRELAX=3 not one of 0,1,2"),
    (_edit(trelax="0.0"), "TRELAX=0.0 must be > 0 when NRELAX=1"),
    (_edit(dumpbytes="2"), "DUMPBYTES=2 not one of 4,8"),
    (_edit(ngrav="63"), "NGRAV=63 must be even and >= 8"),
    (_edit(ngrav="4"), "NGRAV=4 must be even and >= 8"),
    (_edit(nitch="0"), "NITCH=0 must be >= 1"),
    (_edit(gravself="2"), "GRAVSELF=2 not one of 0,1"),
    (_edit(ngravrad="2"), "NGRAVRAD=2 not one of 0,1"),
    (_edit(tf="0"), "TF=0.0 must be > 0"),
    (_edit(tf="-5.0"), "TF=-5.0 must be > 0"),
    (_edit(tf="'abc'"), "TF='abc' must be a real number"),
    (_edit(tf="abc"), "TF='abc' must be a real number"),
    (_edit(tf=".true."), "TF=.TRUE. must be a real number"),
    (_edit(tf="1.0 2.0"), "TF=1.0, 2.0 must be a single value"),
    (_edit(nnopt="48.5"), "NNOPT=48.5 must be an integer"),
    (_edit(n="1.6e4"), "N=16000.0 must be an integer"),
    (_edit(tf=None), "missing required variable TF"),
    (_edit(tf=None, gam=None), "missing required variables TF, GAM"),
    (_edit(nnopt=""), "missing required variable NNOPT"),
    (_edit(hmin="1.0", hmax="0.5"), HMAX_MSG),
    (_edit(alpha="-0.5"), "ALPHA=-0.5 must be >= 0"),
    (_edit(sep0="-3"), "SEP0=-3.0 must be >= 0"),
    (_edit(sol="0"), "SOL=0.0 must be > 0"),
    (" &INPUT\n TF= 10.0 ,\n", EOF_MSG),
    (" &INITT\n INAME='1es'\n &END\n", "no &INPUT namelist group found"),
    ("", "no &INPUT namelist group found"),
]


@pytest.mark.parametrize("text,message", BAD_INPUTS, ids=[m[:40] for _, m in BAD_INPUTS])
def test_bad_sph_input(tmp_path, monkeypatch, text, message):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sph.input").write_text(text)
    with pytest.raises(InputError) as ei:
        inputs.read_input("sph.input")
    assert str(ei.value) == f"sph.input: {message}"
    assert isinstance(ei.value, ValueError) and "\n" not in str(ei.value)


@pytest.mark.parametrize("edit,message", [
    ({"n": "0"}, "N=0 must be >= 1"),
    ({"rns": "0"}, "RNS=0.0 must be > 0"),
    ({"amns": "-1"}, "AMNS=-1.0 must be > 0"),
])
def test_polytrope_values_checked_for_new_runs(tmp_path, monkeypatch, edit, message):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sph.input").write_text(_edit(**edit))
    run = inputs.read_input("sph.input")  # fine for a restart
    with pytest.raises(InputError) as ei:
        inputs.validate(run, "sph.input")
    assert str(ei.value) == f"sph.input: {message}"


def test_good_variants_of_base(tmp_path):
    """Edits that are allowed: NGR > 1 ignores the box, HMIN/HMAX <= 0 disable the clamps."""
    p = tmp_path / "sph.input"
    for edit in ({"ngr": "2", "xgrmin": "1", "xgrmax": "-1"}, {"ngr": "0"}, {"ngr": "57"},
                 {"hmin": "1.0", "hmax": "-1.0"}, {"hmin": "0.5", "hmax": "0.5"},
                 {"nrelax": "0", "trelax": "0.0"}, {"dtout": "-10"}, {"tf": "10"},
                 {"ngr": "398", "xgrlim": "3", "ygrlim": "3", "zgrlim": "3"},
                 {"dumpbytes": "8", "ngrav": "128", "nnmax": "400", "nnopt": "100"}):
        p.write_text(_edit(**edit))
        inputs.read_input(p)


def test_validate_restart_skips_polytrope():
    run = RunInput(tf=1.0, gam=2.0, n=0, nnopt=48, amns=0.0, rns=-1.0)
    inputs.validate(run, "sph.input", need_polytrope=False)
    with pytest.raises(InputError, match=r"^sph.input: N=0 must be >= 1$"):
        inputs.validate(run, "sph.input")
    with pytest.raises(InputError, match=r"^sph.input: AMNS=0.0 must be > 0$"):
        inputs.validate(dataclasses.replace(run, n=10), "sph.input")
    with pytest.raises(InputError, match=r"^sph.input: GAM=1.0 must be > 1$"):
        inputs.validate(dataclasses.replace(run, gam=1.0), "sph.input", need_polytrope=False)


def test_validate_programmatic():
    run = RunInput(tf=1.0, gam=2.0, n=100, nnopt=48)
    inputs.validate(run, "api")
    with pytest.raises(InputError, match=r"^api: N='100' must be an integer$"):
        inputs.validate(dataclasses.replace(run, n="100"), "api")
    with pytest.raises(InputError, match=r"^api: TF=inf must be finite$"):
        inputs.validate(dataclasses.replace(run, tf=float("inf")), "api")
    with pytest.raises(InputError, match=r"^api: NAV=.TRUE. must be an integer$"):
        inputs.validate(dataclasses.replace(run, nav=True), "api")


@pytest.mark.parametrize("iname,changes,message", [
    ("2cs", {}, "SEP0=0.0 must be > 0 for INAME '2cs'"),
    ("2qm", {"sep0": 3.0, "qdar": 1.5}, "QDAR=1.5 must be in (0, 1] for INAME '2qm'"),
    ("2qs", {"sep0": 3.0, "qdar": 0.5, "gam": 1.3}, "GAM=1.3 must be > 4/3 for INAME '2qs'"),
    ("hy1", {"sep0": 3.5, "vpeak": 0.3}, "RP=0.0 must be > 0 for INAME 'hy1'"),
    ("hyq", {"sep0": 3.5, "rp": 0.5}, "VPEAK=0.0 must be > 0 for INAME 'hyq'"),
    ("abc", {}, f"unknown INAME 'abc' (known: {KNOWN})"),
])
def test_validate_with_iname(iname, changes, message):
    run = dataclasses.replace(RunInput(tf=1.0, gam=2.0, n=100, nnopt=48), **changes)
    with pytest.raises(InputError) as ei:
        inputs.validate(run, "sph.input", iname=iname)
    assert str(ei.value) == f"sph.input: {message}"
    inputs.validate(run, "sph.input", iname="1es")  # single stars do not need these


# ------------------------------------------------------------------------------ sph.init


def test_known_and_built_inames():
    # the twelve of StarCrash 1.0 and erg (a MESA star)
    assert len(inputs.KNOWN_INAMES) == 13 and len(set(inputs.KNOWN_INAMES)) == 13
    assert set(inputs.BUILT_INAMES) <= set(inputs.KNOWN_INAMES)
    assert inputs.validate_iname(" 1ES ", "sph.init", require_built=True) == "1es"
    # every setup of StarCrash 1.0 is built
    assert set(inputs.BUILT_INAMES) == set(inputs.KNOWN_INAMES)
    assert inputs.validate_iname("2qm", "sph.init", require_built=True) == "2qm"


@pytest.mark.parametrize("text,message", [
    (" &INITT\n INAME='xyz'\n &END\n", f"unknown INAME 'xyz' (known: {KNOWN})"),
    (" &INITT\n &END\n", "missing required variable INAME"),
    (" &INITT\n INAME='1es'\n N=3\n &END\n", "unknown variable 'N' in &INITT (only INAME)"),
    (" &INITT\n INAME=5\n &END\n", "INAME=5 must be a character string"),
    (" &INITT\n INAME='1es' '1em'\n &END\n", "INAME='1es', '1em' must be a single value"),
    (" &INPUT\n TF=1\n &END\n", "no &INITT namelist group found"),
])
def test_bad_sph_init(tmp_path, monkeypatch, text, message):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sph.init").write_text(text)
    with pytest.raises(InputError) as ei:
        inputs.read_init("sph.init")
    assert str(ei.value) == f"sph.init: {message}"


def test_read_init_case_and_write(tmp_path):
    p = tmp_path / "sph.init"
    p.write_text("&initt iname='1EM' /\n")
    assert inputs.read_init(p) == "1em"
    with pytest.raises(InputError, match="unknown INAME 'zzz'"):
        inputs.write_init(p, "zzz")
    assert inputs.read_init(p) == "1em"


def test_unreadable_file(tmp_path):
    with pytest.raises(InputError, match=r"nope.input: cannot read"):
        inputs.read_input(tmp_path / "nope.input")
