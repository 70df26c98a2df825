"""`starcrash init DIR --setup erg --profile FILE`: a run folder for a star from a MESA profile.

* The written files for the Sun (shared/data/mesa): every variable of sph.input, sph.init, the
  profile copied byte for byte (PROFILEFILE = its name, a path relative to the run folder); the
  folder passes `starcrash.inputs` (the core's checks) and `starcrash run`'s validation, and
  starcrash.x (and `starcrash run`) start it and write dumps.
* Bad input (no or a bad profile, --legacy, the core-mass rules, options erg does not take, an
  existing sph.input): one line, exit 2, nothing written.
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from corehelp import mpi_env, run_cli, run_exe
from starcrash import driver, inputs, mesa
from starcrash import io as scio
from test_mesa_profile import MS2, SUN, _lines, _write, mesa_file

#: The default code units MUNIT [g] and RUNIT [cm] (1 Msun, 1 Rsun).
MUNIT, RUNIT = 1.9891e33, 6.9599e10


def _sun_mass() -> float:
    """The Sun's mass in MUNIT as the core takes it: the mass column at the surface (0.99985
    Msun of MESA r12778, 1.9892e33 g)."""
    return float(mesa.read_mesa_profile(mesa_file(SUN)).mass_g[-1]) / MUNIT


def _init(d: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return run_cli(["init", str(d), "--setup", "erg", *args])


def _ok(proc: subprocess.CompletedProcess[str]) -> subprocess.CompletedProcess[str]:
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    return proc


def _refused_line(proc: subprocess.CompletedProcess[str]) -> str:
    """The one error line of a refusal (exit 2)."""
    assert proc.returncode == 2, proc.stdout[-2000:] + proc.stderr[-2000:]
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("starcrash: error: "), proc.stderr
    return lines[0][len("starcrash: error: "):]


# Validation V108 (README)
def test_init_erg_writes_the_sun(tmp_path: Path) -> None:
    """The defaults for the Sun: the modern formulation (NGRADH = 1, Wendland C4, NNOPT = 100,
    NNMAX = 300), NINTVAR = 2, NEOS = 1, STELLAREVOLUTIONCODETYPE = 1, N = 20000, relaxation
    over the whole run with TRELAX = t_dyn/2 = 0.5, TF = 5 t_dyn = 5, DTOUT = 1 (t_dyn =
    sqrt(R^3/M) = 1.008, rounded to 1.0), NGR = 2 with the limits at 3 R, no AV, no h clamp;
    AMNS, RNS the profile's mass and radius to 4 digits. Every variable read back equals these
    values (the others are the table's defaults), the profile's copy is the source byte for
    byte, and the folder passes the core's checks (starcrash.inputs) and `starcrash run`'s."""
    src = mesa_file(SUN)
    d = tmp_path / "sun"
    proc = _ok(_init(d, "--profile", str(src), "--n", "20000"))
    assert sorted(p.name for p in d.iterdir()) == sorted(["sph.input", "sph.init", SUN])
    assert (d / SUN).read_bytes() == src.read_bytes()
    assert inputs.read_init(d / "sph.init") == "erg"
    run = inputs.read_input(d / "sph.input")
    expect = dataclasses.replace(
        inputs.RunInput(tf=5.0, gam=5.0 / 3.0, n=20000, nnopt=100), dtout=1.0, nav=0, alpha=0.0,
        beta=0.0, eta2=0.0, ngr=2, xgrmin=0.0, xgrmax=0.0, ygrmin=0.0, ygrmax=0.0, zgrmin=0.0,
        zgrmax=0.0, xgrlim=3.0, ygrlim=3.0, zgrlim=3.0, hmin=-1.0, hmax=-1.0, nrelax=1,
        trelax=0.5, sep0=0.0, qdar=1.0, amns=0.9999, rns=1.005, rp=0.0, vpeak=0.0, treloff=5.05,
        ngravrad=0, sol=1000.0, nnmax=300, nkernel=2, ngradh=1, neos=1, nintvar=2,
        profilefile=SUN, stellarevolutioncodetype=1, densityexponent=0.5, mco=0.0, hco=0.0,
        munit=MUNIT, runit=RUNIT)
    assert run == expect
    text = (d / "sph.input").read_text()
    for line in (" NEOS= 1 ,", " NINTVAR= 2 ,", f" PROFILEFILE= '{SUN}' ,",
                 " STELLAREVOLUTIONCODETYPE= 1 ,", " DENSITYEXPONENT= 0.5 ,", " NGRADH= 1 ,",
                 " NKERNEL= 2 ,", " NNMAX= 300 ,"):
        assert line in text.splitlines(), line
    assert "MCO" not in text and "MUNIT" not in text   # at their defaults: not written
    # the star of the profile in code units, as the core computes it (setups_profile)
    prof = mesa.read_mesa_profile(d / SUN)
    mstar, rstar = prof.mass_g[-1] / run.munit, prof.star_radius_cm / run.runit
    assert (round(mstar, 4), round(rstar, 3)) == (run.amns, run.rns)
    assert np.sqrt(rstar**3 / mstar) == pytest.approx(1.008, abs=5e-4)
    inputs.validate(run, "sph.input", iname="erg")
    checked, iname, restart = driver.prepare(d)
    assert (checked, iname, restart) == (run, "erg", False)
    out = proc.stdout
    for words in ("starcrash init: erg", f"star        {SUN}: M = 0.9999, R = 1.005",
                  "NEOS = 1 (ideal gas + radiation), NINTVAR = 2 (u)",
                  "NNOPT = 100 (NNMAX = 300)", "TF = 5 (t_dyn = sqrt(R^3/M) = 1.008), DTOUT = 1",
                  "TRELAX = 0.5, relaxing the whole run", "NGR = 2 (box = particle extent)",
                  f"{d}/{SUN}", f"next        starcrash run {d}"):
        assert words in out, (words, out)


def test_init_erg_defaults_follow_the_star(tmp_path: Path) -> None:
    """The times scale with the star's t_dyn in code units: the 2 Msun star (M = 1.999, R =
    1.721, t_dyn = 1.597 -> 1.6) gets TF = 8, TRELAX = 0.8, DTOUT = 1.6, limits 5.2; the Sun in
    RUNIT = 0.1 Rsun (R = 10.05, t_dyn = 31.9 -> 32) TF = 160, TRELAX = 16, and RUNIT is
    written."""
    d = tmp_path / "ms"
    _ok(_init(d, "--profile", str(mesa_file(MS2))))
    run = inputs.read_input(d / "sph.input")
    assert (run.tf, run.trelax, run.dtout, run.amns, run.rns, run.xgrlim) == (
        8.0, 0.8, 1.6, 1.999, 1.721, 5.2)
    d = tmp_path / "units"
    _ok(_init(d, "--profile", str(mesa_file(SUN)), "--runit", "6.9599e9"))
    run = inputs.read_input(d / "sph.input")
    assert (run.tf, run.trelax, run.dtout, run.rns, run.runit) == (160.0, 16.0, 32.0, 10.05,
                                                                   6.9599e9)
    assert " RUNIT= 6959900000.0 ," in (d / "sph.input").read_text().splitlines()
    driver.prepare(d)


CORE_RUNS = {
    "sun": (),
    "neos0": ("--neos", "0"),
    "core_mass": ("--mco", "0.1", "--hco", "0.05"),
}


# Validation V108 (README)
@pytest.mark.parametrize("case", sorted(CORE_RUNS))
def test_init_erg_folder_runs(tmp_path: Path, case: str) -> None:
    """The written folder started by starcrash.x: the Sun at 800 particles (791 kept) to TF =
    0.1 writes dumps whose masses sum to the star's mass (1e-12) with NEOS and NINTVAR of
    sph.input; with --mco 0.1 --hco 0.05 the core point mass is in the dumps and the gas holds
    the rest; with --neos 0 the ideal-gas star runs too."""
    d = tmp_path / case
    _ok(_init(d, "--profile", str(mesa_file(SUN)), "--n", "800", "--tf", "0.1", "--dtout",
              "0.05", "--dumpbytes", "8", *CORE_RUNS[case]))
    px = run_exe(d)
    assert px.returncode == 0, px.stdout[-2000:] + px.stderr[-2000:]
    dumps = scio.iter_dumps(d)
    assert len(dumps) >= 2
    first, last = scio.read_dump(dumps[0]), scio.read_dump(dumps[-1])
    assert first.n == 791 and last.t == pytest.approx(0.1)
    run = inputs.read_input(d / "sph.input")
    assert (last.neos, last.nintvar) == (run.neos, 2)
    assert np.all(last.a > 0)
    mco = run.mco
    assert abs(float(np.sum(last.am)) + mco - _sun_mass()) < 1e-12
    if mco > 0:
        assert last.ptmass.shape == (1, 8) and last.ptmass[0, 0] == 0.1
        assert last.ptmass[0, 7] == 0.05


def test_init_erg_then_starcrash_run(tmp_path: Path) -> None:
    """`starcrash run` relaxes the folder as starcrash.x does (a short run: it ends at TF)."""
    d = tmp_path / "sun"
    _ok(_init(d, "--profile", str(mesa_file(SUN)), "--n", "800", "--tf", "0.02"))
    proc = _ok(run_cli(["run", str(d)]))
    assert "starcrash run finished" in proc.stdout and "N = 791" in proc.stdout
    assert (d / "out000.sph").is_file()


def _bad_profile(tmp: Path, kind: str) -> Path:
    """A profile outside the run folder: missing, or the Sun's with its last row cut short."""
    p = tmp / "profiles" / "p.data"
    if kind == "truncated":
        p.parent.mkdir(parents=True, exist_ok=True)
        ls = _lines(SUN)
        _write(p, ls[:-1] + [ls[-1][: len(ls[-1]) // 2]])
    return p


@pytest.mark.parametrize("kind", ["missing", "truncated"])
def test_init_erg_refuses_a_bad_profile(tmp_path: Path, kind: str) -> None:
    """The one line of starcrash.mesa's reader (the core's too, V103), exit 2, nothing written."""
    p = _bad_profile(tmp_path, kind)
    with pytest.raises(mesa.MesaProfileError) as exc:
        mesa.read_mesa_profile(p)
    d = tmp_path / "x"
    assert _refused_line(_init(d, "--profile", str(p))) == str(exc.value)
    assert not d.exists()


#: name: (arguments after `starcrash init DIR --setup erg`, words of the one line)
ERG_REFUSALS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "no_profile": ((), ("--profile PATH is needed for 'erg'",)),
    "legacy": (("--legacy", "--profile", "SUN"), ("--legacy", "StarCrash 1.0 has no setup")),
    "legacy_interactive": (("--legacy", "--interactive"), ("--legacy", "StarCrash 1.0 has no")),
    "mco_above_mass": (("--profile", "SUN", "--mco", "1.0", "--hco", "0.05"),
                       ("--mco 1: MCO must be below the mass 0.999898 (in MUNIT) of the "
                        f"star of PROFILEFILE={SUN}",)),
    "mco_at_mass": (("--profile", "SUN", "--mco", "MSTAR", "--hco", "0.05"),
                    ("MCO must be below the mass 0.999898",)),
    "hco_zero": (("--profile", "SUN", "--mco", "0.1", "--hco", "0"),
                 ("--hco 0: HCO must be > 0 with MCO = 0.1",)),
    "hco_negative": (("--profile", "SUN", "--mco", "0.1", "--hco", "-0.05"),
                     ("--hco -0.05: HCO must be > 0 with MCO = 0.1",)),
    "hco_missing": (("--profile", "SUN", "--mco", "0.1"),
                    ("--mco 0.1 needs --hco: HCO must be > 0 with MCO > 0",)),
    "hco_without_mco": (("--profile", "SUN", "--hco", "0.05"), ("--hco means nothing",)),
    "amns": (("--profile", "SUN", "--amns", "2"), ("--amns cannot be chosen for 'erg'",)),
    "gam_with_neos1": (("--profile", "SUN", "--gam", "1.4"), ("--gam means nothing", "NEOS=1")),
    "neos_2": (("--profile", "SUN", "--neos", "2"), ("--neos 2 not one of",)),
    "densityexponent": (("--profile", "SUN", "--densityexponent", "1.5"),
                        ("DENSITYEXPONENT=1.5",)),
    "box_too_small": (("--profile", "SUN", "--ngr", "1", "--box", "0.9"),
                      ("--box 0.9", "does not cover")),
}


@pytest.mark.parametrize("case", sorted(ERG_REFUSALS))
def test_init_erg_refuses(tmp_path: Path, case: str) -> None:
    """One line naming the option (and the variable), exit 2, nothing written."""
    args, words = ERG_REFUSALS[case]
    given = {"SUN": str(mesa_file(SUN)), "MSTAR": repr(_sun_mass())}
    d = tmp_path / "x"
    line = _refused_line(_init(d, *(given.get(a, a) for a in args)))
    for w in words:
        assert w in line, (w, line)
    assert not d.exists()


def test_erg_options_refused_for_other_setups(tmp_path: Path) -> None:
    d = tmp_path / "x"
    for args in (("--profile", str(mesa_file(SUN))), ("--mco", "0.1"), ("--neos", "1")):
        line = _refused_line(run_cli(["init", str(d), "--setup", "1es", *args]))
        assert f"{args[0]} is only for the MESA-profile setup 'erg', not '1es'" == line
    assert not d.exists()


def test_init_erg_does_not_overwrite(tmp_path: Path) -> None:
    """An existing sph.input (or another file of the profile's name) stays without --force; a
    profile already in the folder is used where it is (not copied)."""
    src = mesa_file(SUN)
    d = tmp_path / "sun"
    _ok(_init(d, "--profile", str(src), "--n", "3000"))
    before = (d / "sph.input").read_bytes()
    line = _refused_line(_init(d, "--profile", str(src), "--n", "5000"))
    assert line == f"{d / 'sph.input'}: already exists (use --force to overwrite)"
    assert (d / "sph.input").read_bytes() == before
    _ok(_init(d, "--profile", str(src), "--n", "5000", "--force"))
    assert inputs.read_input(d / "sph.input").n == 5000
    # the profile in the run folder itself: PROFILEFILE names it, nothing is copied
    e = tmp_path / "here"
    e.mkdir()
    _write(e / "star.data", _lines(SUN))
    _ok(_init(e, "--profile", str(e / "star.data")))
    assert sorted(p.name for p in e.iterdir()) == ["sph.init", "sph.input", "star.data"]
    assert inputs.read_input(e / "sph.input").profilefile == "star.data"
    # a different file of the profile's name in the folder is not overwritten
    f = tmp_path / "other"
    f.mkdir()
    (f / SUN).write_text("not a profile\n")
    line = _refused_line(_init(f, "--profile", str(src)))
    assert line == f"{f / SUN}: already exists (use --force to overwrite)"
    assert (f / SUN).read_text() == "not a profile\n"
    assert not (f / "sph.input").exists()


def test_init_erg_interactive(tmp_path: Path) -> None:
    """--interactive asks for the profile first (a bad path is explained and asked again), then
    N, the times, NEOS, NAV, DENSITYEXPONENT and the core point mass (0: no HCO asked)."""
    d = tmp_path / "ask"
    # profile: missing, then the Sun; N 800; NNOPT, NRELAX, TRELAX default; TF 1; TRELOFF,
    # DTOUT, NEOS, NAV default; DENSITYEXPONENT 0.7; MCO 0.1 with HCO 0 (refused), again 0.1,
    # HCO 0.05.
    answers = "\n".join([str(tmp_path / "nope.data"), str(mesa_file(SUN)), "800", "", "", "",
                         "1", "", "", "", "", "0.7", "0.1", "0", "0.1", "0.05"]) + "\n"
    proc = subprocess.run([sys.executable, "-m", "starcrash.cli", "init", str(d), "--setup", "erg",
                           "--interactive"], input=answers, env=mpi_env(), capture_output=True,
                          text=True, timeout=120)
    _ok(proc)
    assert f"{tmp_path / 'nope.data'}: no such file" in proc.stdout
    assert "--hco 0: HCO must be > 0 with MCO = 0.1" in proc.stdout
    run = inputs.read_input(d / "sph.input")
    assert (run.n, run.tf, run.trelax, run.dtout, run.neos, run.nav) == (800, 1.0, 0.5, 0.2, 1, 0)
    assert (run.densityexponent, run.mco, run.hco, run.profilefile) == (0.7, 0.1, 0.05, SUN)
    assert (d / SUN).read_bytes() == mesa_file(SUN).read_bytes()
