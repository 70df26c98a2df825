"""Issue 18, the user's side of the formulation (NGRADH, NKERNEL, NAV) of a run.

* ``starcrash init`` gives new runs the modern formulation (variational grad-h SPH, Wendland C4
  with NNOPT = 100, the Cullen-Dehnen switch where there is a dynamical phase) and
  ``starcrash init --legacy`` writes, byte for byte, what init wrote before (tests/init_legacy:
  the files of commit d93b9d8 for 22 cases of every setup);
* both run logs (starcrash.x's parameters, ``starcrash run``'s first line and summary) and
  ``starcrash info`` (a run folder, a dump with its sph.input) name the formulation in one line;
* the Python-built initial conditions (starcrash.initial) take their h and density from the
  core's grad-h solve when the run has NGRADH = 1, so that the run starts from exactly the
  state they describe; with NGRADH = 0 they are what they were.
"""

from __future__ import annotations

import dataclasses
import io
import math
import shlex
import subprocess
from pathlib import Path

import numpy as np
import pytest

from corehelp import mpi_env, run_cli, starcrash_exe, write_init, write_input
from starcrash import cli, initial, inputs, variables
from starcrash import io as scio

REPO = Path(__file__).resolve().parents[1]
LEGACY = REPO / "tests" / "init_legacy"


def _cases() -> dict[str, tuple[list[str], str]]:
    """tests/init_legacy/cases.txt: {name: (arguments after DIR, standard input)}."""
    out: dict[str, tuple[list[str], str]] = {}
    for line in (LEGACY / "cases.txt").read_text().splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        name, rest = line.split(":", 1)
        args, _, stdin = rest.partition(" <<< ")
        argv = [str(REPO / a) if a.startswith("inputs/") else a for a in shlex.split(args)]
        out[name.strip()] = (argv, stdin.replace("\\n", "\n"))
    return out


CASES = _cases()


def _init(tmp: Path, name: str, *extra: str, monkeypatch: pytest.MonkeyPatch) -> Path:
    """`starcrash init DIR ARGS EXTRA` of case `name` (in this process); returns DIR."""
    argv, stdin = CASES[name]
    d = tmp / name
    monkeypatch.setattr("sys.stdin", io.StringIO(stdin))
    assert cli.main(["init", str(d), *extra, *argv]) == 0
    return d


# Validation V91 (README)
@pytest.mark.parametrize("name", sorted(CASES))
def test_init_legacy_writes_what_init_wrote_before(tmp_path: Path, name: str,
                                                   monkeypatch: pytest.MonkeyPatch,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    """--legacy: the same files, byte for byte, as starcrash init before issue 18; the copies
    of pos.sph / pos2.sph are their sources."""
    assert len(CASES) >= 22
    d = _init(tmp_path, name, "--legacy", monkeypatch=monkeypatch)
    expected = sorted(p.name for p in (LEGACY / name).iterdir())
    written = sorted(p.name for p in d.iterdir())
    copies = [n for n in written if n in ("pos.sph", "pos2.sph")]
    assert sorted(set(written) - set(copies)) == expected
    for fname in expected:
        assert (d / fname).read_bytes() == (LEGACY / name / fname).read_bytes(), fname
    argv = CASES[name][0]
    for fname in copies:
        src = Path(argv[argv.index("--" + fname[:-4]) + 1])
        assert (d / fname).read_bytes() == src.read_bytes()
    assert "formulation StarCrash 1.0 (NGRADH=0), cubic spline kernel (NKERNEL=0)" in \
        capsys.readouterr().out


# Validation V92 (README)
@pytest.mark.parametrize("name", sorted(CASES))
def test_init_gives_new_runs_the_modern_formulation(tmp_path: Path, name: str,
                                                   monkeypatch: pytest.MonkeyPatch,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    """Without --legacy: NGRADH = 1, NKERNEL = 2, NNMAX = 300, NNOPT = 100 where the legacy
    NNOPT came from the particle count, NAV = 4 where the legacy template wrote Monaghan AV (its
    ALPHA, BETA, ETA2 kept); everything else as --legacy writes it."""
    modern = inputs.read_input(_init(tmp_path / "m", name, monkeypatch=monkeypatch) / "sph.input")
    out = capsys.readouterr().out
    legacy = inputs.read_input(LEGACY / name / "sph.input")
    argv = CASES[name][0]
    relaxed = "--pos" in argv
    assert (modern.ngradh, modern.nkernel, modern.nnmax) == (1, 2, 300)
    if "--nnopt" in argv or relaxed:
        assert modern.nnopt == legacy.nnopt
    else:
        assert legacy.nnopt < 50 and modern.nnopt == 100
    if "--nav" in argv or legacy.nav == 0:
        assert modern.nav == legacy.nav
    else:
        assert (legacy.nav, modern.nav) == (2, 4)
    same = dataclasses.replace(modern, ngradh=0, nkernel=0, nnmax=200, nnopt=legacy.nnopt,
                               nav=legacy.nav)
    assert same == legacy
    assert f"formulation {variables.formulation(1, 2, modern.nav)}" in out
    if modern.nav == 4:
        assert "NAV = 4 (Cullen-Dehnen switch), ALPHA = 0.5 (maximum)" in out


INIT_FORMULATION_REFUSALS = {
    "ngradh_2": (["--setup", "1es", "--ngradh", "2"], ("--ngradh 2", "not one of")),
    "nkernel_5": (["--setup", "1es", "--nkernel", "5"], ("--nkernel 5", "Wendland C4")),
    "nav_5": (["--setup", "1em", "--nav", "5"], ("--nav 5", "Cullen-Dehnen")),
    "gradh_nnopt": (["--setup", "1es", "--nnopt", "20"],
                    ("NNOPT=20 must be > 20.63 for NGRADH=1 with NKERNEL=2 (Wendland C4)",)),
}


# Validation V92 (README)
@pytest.mark.parametrize("case", sorted(INIT_FORMULATION_REFUSALS))
def test_init_refuses_a_bad_formulation(tmp_path: Path, case: str) -> None:
    """One line, exit 2, nothing written; NNOPT at the C4 self count is the cross rule's line."""
    args, words = INIT_FORMULATION_REFUSALS[case]
    d = tmp_path / "x"
    proc = run_cli(["init", str(d), *args])
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("starcrash: error:")]
    assert len(lines) == 1, proc.stderr
    for w in words:
        assert w in lines[0], lines[0]
    assert not d.exists() or not any(d.iterdir())


def test_init_options_choose_the_formulation(tmp_path: Path) -> None:
    """--ngradh/--nkernel override either default; the spline keeps its particle-count NNOPT."""
    d = tmp_path / "spline"
    assert run_cli(["init", str(d), "--setup", "1em", "--nkernel", "0"]).returncode == 0
    run = inputs.read_input(d / "sph.input")
    assert (run.ngradh, run.nkernel, run.nnopt) == (1, 0, 46)
    d = tmp_path / "c6"
    assert run_cli(["init", str(d), "--legacy", "--setup", "1em", "--nkernel", "1",
                    "--ngradh", "1"]).returncode == 0
    run = inputs.read_input(d / "sph.input")
    assert (run.ngradh, run.nkernel, run.nnopt, run.nnmax) == (1, 1, 100, 200)


# ---------------------------------------------------------------------------------------------
# The formulation in the run logs and in starcrash info
# ---------------------------------------------------------------------------------------------

#: (NGRADH, NKERNEL, NAV, NRELAX) of the small runs below.
RUNS = {"legacy": (0, 0, 2, 0), "gradh_c4": (1, 2, 0, 1)}


def _small_run(d: Path, ngradh: int, nkernel: int, nav: int, nrelax: int) -> Path:
    d.mkdir(parents=True)
    av = dict(alpha=0.5, beta=1.0, eta2=0.01) if nav else {}
    write_input(d / "sph.input", n=1000, nnopt=40, tf=0.01, dtout=0.01, nrelax=nrelax,
                trelax=1.0 if nrelax else 0.0, nav=nav, ngradh=ngradh, nkernel=nkernel, **av)
    write_init(d / "sph.init", "1es")
    return d


# Validation V93 (README)
@pytest.mark.parametrize("which", sorted(RUNS))
def test_both_run_logs_and_info_name_the_formulation(tmp_path: Path, which: str) -> None:
    """starcrash.x's parameters end with 'formulation: ...'; `starcrash run` prints the same
    line before its progress and in its summary; `starcrash info` shows it for the run folder
    and for a dump beside its sph.input (NAV from the dump), and says when it cannot know."""
    ngradh, nkernel, nav, nrelax = RUNS[which]
    text = variables.formulation(ngradh, nkernel, nav)
    if which == "legacy":
        assert text == "StarCrash 1.0 (NGRADH=0), cubic spline kernel (NKERNEL=0), Monaghan AV " \
                       "(NAV=2)"
    else:
        assert text == "variational grad-h SPH (NGRADH=1), Wendland C4 kernel (NKERNEL=2), no AV " \
                       "(NAV=0)"
    dx = _small_run(tmp_path / "x", *RUNS[which])
    px = subprocess.run([starcrash_exe()], cwd=dx, env=mpi_env(), capture_output=True, text=True,
                        timeout=300)
    assert px.returncode == 0, px.stdout[-2000:] + px.stderr[-2000:]
    log = px.stdout.splitlines()
    k = log.index(" formulation: " + text)
    assert log[k - 1].startswith(" NGRAV=")   # the last line of the parameters, then this one

    dp = _small_run(tmp_path / "py", *RUNS[which])
    pp = run_cli(["run", str(dp)], timeout=300)
    assert pp.returncode == 0, pp.stdout[-2000:] + pp.stderr[-2000:]
    out = pp.stdout.splitlines()
    assert out[0] == "formulation: " + text
    assert "  formulation        " + text in out
    verbose = run_cli(["run", str(_small_run(tmp_path / "v", *RUNS[which])), "--verbose"],
                      timeout=300)
    assert verbose.stdout.count("formulation: " + text) == 1   # the core's line only

    info = run_cli(["info", str(dp), str(dp / "out000.sph")])
    assert info.returncode == 0, info.stderr
    lines = info.stdout.splitlines()
    assert lines[0] == f"{dp}: run folder"
    assert lines.count("  formulation: " + text) == 2
    assert "  start: a new run of INAME '1es' (sph.init)" in lines
    lone = tmp_path / "lone"
    lone.mkdir()
    (lone / "out000.sph").write_bytes((dp / "out000.sph").read_bytes())
    info = run_cli(["info", str(lone / "out000.sph")])
    assert info.returncode == 0 and "  formulation: unknown (a dump does not record NGRADH and " \
        "NKERNEL, and no sph.input is beside it)" in info.stdout.splitlines()


# ---------------------------------------------------------------------------------------------
# Python-built initial conditions
# ---------------------------------------------------------------------------------------------


def _sph_density_before(x, y, z, m, h, nnopt: int, passes: int = 10) -> tuple[np.ndarray, ...]:
    """sph_density as it was before issue 18 (NENE + ADJUST passes, then RHOS), verbatim."""
    from starcrash import _core

    zeros = np.zeros(len(np.asarray(x)))
    arrs = initial.validate_arrays(x, y, z, zeros, zeros, zeros, m, h, zeros)
    n = len(arrs[0])
    run = inputs.RunInput(tf=1.0, gam=5.0 / 3.0, n=n, nnopt=nnopt, nnmax=200, ngr=0,
                          hmin=-1.0, hmax=-1.0)
    args = run.as_dict()
    args["quiet"] = 1
    _core.sc_set_input(**args)
    from mpi4py import MPI

    _core.sc_load_particles(MPI.COMM_WORLD.py2f(), *arrs)
    hp = arrs[7].copy()
    for _ in range(passes):
        _core.sc_nene(n, 1)
        hp = _core.sc_adjust(n)
    _core.sc_nene(n, 1)
    rho, _ = _core.sc_rhos(n)
    return np.array(hp, dtype=np.float64), np.array(rho, dtype=np.float64)


def _u_of(p: initial.Particles, rho: np.ndarray, gam: float) -> float:
    """The thermal energy sum m A rho^(Gamma-1)/(Gamma-1) of the particles at density rho."""
    return float(np.sum(p.m * p.A * rho ** (gam - 1.0)) / (gam - 1.0))


# Validation V94 (README)
def test_initial_conditions_with_ngradh_0_are_unchanged() -> None:
    """NGRADH = 0 (the default): sph_density, sedov and evrard give the same bits as before."""
    pos = initial.uniform_sphere_lattice(500)
    n = len(pos)
    m = np.full(n, 1.0 / n)
    h0 = initial.smoothing_lengths(m, np.full(n, 3.0 / (4.0 * math.pi)), 40)
    before = _sph_density_before(pos[:, 0], pos[:, 1], pos[:, 2], m, h0, 40)
    for now in (initial.sph_density(pos[:, 0], pos[:, 1], pos[:, 2], m, h0, 40),
                initial.sph_density(pos[:, 0], pos[:, 1], pos[:, 2], m, h0, 40, ngradh=0,
                                    nkernel=0)):
        assert all(np.array_equal(a, b) for a, b in zip(now, before, strict=True))
    s = initial.sedov(500, nnopt=40)
    h, rho = _sph_density_before(s.x, s.y, s.z, s.m,
                                 initial.smoothing_lengths(s.m, np.ones(s.n), 40), 40)
    assert np.array_equal(s.h, h)
    r = np.sqrt(s.x**2 + s.y**2 + s.z**2)   # the energy deposit of sedov before issue 18
    q = r / float(h[np.argmin(r)])
    w = np.where(q < 1, 1 - 1.5 * q**2 + 0.75 * q**3, np.where(q < 2, 0.25 * (2 - q) ** 3, 0.0))
    u = np.full(s.n, 1.0e-6) + 1.0 * w / np.sum(s.m * w)
    gm1 = 5.0 / 3.0 - 1.0
    assert np.array_equal(s.A, gm1 * u / rho**gm1)
    assert _u_of(s, rho, 5.0 / 3.0) == pytest.approx(s.n * s.m[0] * 1e-6 + 1.0, rel=1e-12)
    e = initial.evrard(500, nnopt=40)
    r = np.sqrt(e.x**2 + e.y**2 + e.z**2)
    h, rho = _sph_density_before(e.x, e.y, e.z, e.m,
                                 initial.smoothing_lengths(e.m, 1.0 / (2.0 * math.pi * r), 40), 40)
    assert np.array_equal(e.h, h)
    assert np.array_equal(e.A, gm1 * 0.05 / rho**gm1)


# Validation V95 (README)
@pytest.mark.parametrize("nkernel", [0, 2])
def test_sedov_with_gradh_starts_with_exactly_its_energy(tmp_path: Path, nkernel: int) -> None:
    """sedov(ngradh=1) takes h and rho from the core's grad-h solve (sc_nene_rhos): the run
    that write_run starts (LFSTART's own solve, 8-byte restart.sph) keeps those h bit for bit,
    and its thermal energy is sum m u_cold + E to round-off. Built with NGRADH = 0, the same
    run re-solves h (by 13-16%) and starts with a thermal energy off by 8e-5 (C4) to 1.5e-3
    (spline) instead."""
    gam = 5.0 / 3.0
    run = inputs.RunInput(tf=0.01, gam=gam, n=1, nnopt=60, ngr=0, nav=2, alpha=1.0, beta=2.0,
                          eta2=0.01, dtout=0.01, ngradh=1, nkernel=nkernel)
    p = initial.sedov(600, nnopt=60, gam=gam, ngradh=1, nkernel=nkernel)
    target = 1.0 + 1e-6 * float(np.sum(p.m))   # E + u_cold M
    dump = scio.read_dump(initial.write_run(tmp_path / "gradh", *p.arrays(), run, dumpbytes=8))
    assert np.array_equal(dump.hp, p.h)
    assert _u_of(p, np.asarray(dump.rho), gam) == pytest.approx(target, rel=1e-12)
    h, rho = initial.sph_density(p.x, p.y, p.z, p.m, p.h, 60, ngradh=1, nkernel=nkernel)
    assert np.array_equal(h, p.h) and np.array_equal(rho, np.asarray(dump.rho))

    q = initial.sedov(600, nnopt=60, gam=gam)   # the StarCrash 1.0 densities
    dump = scio.read_dump(initial.write_run(tmp_path / "spline", *q.arrays(), run, dumpbytes=8))
    assert abs(_u_of(q, np.asarray(dump.rho), gam) / target - 1.0) > 1e-5
    assert np.max(np.abs(np.asarray(dump.hp) / q.h - 1.0)) > 0.05


# Validation V95 (README)
def test_evrard_with_gradh_has_u0_per_unit_mass_at_the_run_density(tmp_path: Path) -> None:
    """evrard(ngradh=1, nkernel=2): U = u0 M with the density the NGRADH = 1 run starts from."""
    gam = 5.0 / 3.0
    p = initial.evrard(600, nnopt=60, gam=gam, ngradh=1, nkernel=2)
    run = inputs.RunInput(tf=0.01, gam=gam, n=1, nnopt=60, ngr=2, dtout=0.01, ngradh=1,
                          nkernel=2)
    dump = scio.read_dump(initial.write_run(tmp_path / "e", *p.arrays(), run, dumpbytes=8))
    assert np.array_equal(dump.hp, p.h)
    assert _u_of(p, np.asarray(dump.rho), gam) == pytest.approx(0.05 * float(np.sum(p.m)),
                                                                rel=1e-12)


def test_write_run_refuses_nnopt_below_the_gradh_self_count(tmp_path: Path) -> None:
    """The cross rule applies to Python-built runs too (before anything is written)."""
    p = initial.sedov(300, nnopt=40)
    run = inputs.RunInput(tf=0.01, gam=5.0 / 3.0, n=1, nnopt=20, ngr=0, ngradh=1, nkernel=2)
    with pytest.raises(inputs.InputError, match=r"NNOPT=20 must be > 20\.63 for NGRADH=1"):
        initial.write_run(tmp_path / "r", *p.arrays(), run)
    assert not (tmp_path / "r").exists()
    with pytest.raises(inputs.InputError, match=r"sph_density: NNOPT=28 must be > 28\.44"):
        initial.sph_density(p.x, p.y, p.z, p.m, p.h, 28, ngradh=1, nkernel=1)
