"""Collisions on any Kepler orbit: hy1 / hyq with E0 >= 0 (StarSmasher's name).

The orbit of periastron RP and eccentricity E0 (bound, parabolic or hyperbolic) replaces the
hyperbola of RP and VPEAK; SEP0 = 0 lets the setup start the stars where each is undisturbed
(the companion's tidal acceleration across it 1% of its surface gravity), at least at RP and at
most at the apocentre. The stars are the relaxed 1961-particle polytropes of inputs/hy1 and
inputs/hyq. Code units (G = 1).
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from scipy import integrate

from corehelp import run_cli, run_exe
from starcrash import inputs, setup_dialog
from starcrash import io as scio
from test_binaries import INPUTS, SQ3, build, start

#: The fraction of the surface gravity that the companion's tide may reach at the start.
TIDE_START = 0.01


def star_radius(pos: scio.Pos) -> float:
    """Distance of the star's outermost particle from its centre of mass."""
    c = (pos.am[:, None] * pos.pos).sum(axis=0) / pos.total_mass
    return float(np.max(np.linalg.norm(pos.pos - c, axis=1)))


def expected_start(m1: float, m2: float, r1: float, r2: float, rp: float, e0: float) -> float:
    """Where an E0 >= 0 encounter with SEP0 = 0 starts: 2 m_j r_i / r^3 = TIDE_START m_i / r_i^2
    for the more perturbed star, then at least RP and at most the apocentre."""
    r0 = max(r1 * (2 * m2 / (TIDE_START * m1)) ** (1 / 3),
             r2 * (2 * m1 / (TIDE_START * m2)) ** (1 / 3))
    r0 = max(r0, rp)
    if e0 < 1:
        r0 = min(r0, rp * (1 + e0) / (1 - e0))
    return r0


def relative_elements(dr: np.ndarray, dv: np.ndarray, mt: float) -> tuple[float, float, float]:
    """Specific orbital energy, specific angular momentum and eccentricity of a relative orbit
    (valid for every conic: e^2 = 1 + 2 eps l^2 / mt^2)."""
    eps = 0.5 * float(dv @ dv) - mt / float(np.linalg.norm(dr))
    ell = float(np.linalg.norm(np.cross(dr, dv)))
    return eps, ell, float(np.sqrt(max(1.0 + 2.0 * eps * ell**2 / mt**2, 0.0)))


def time_to_periastron(mt: float, rp: float, e0: float, r0: float) -> float:
    """Independent of the setup's closed forms: t = integral from rp to r0 of dr / |dr/dt| with
    (dr/dt)^2 = mt (2/r - (1-e)/rp) - mt rp (1+e)/r^2, by QUADPACK's QAWS for the inverse square
    root at the turning points (rp; and the apocentre, where a bound orbit starts there)."""
    def rdot2(r: float) -> float:
        r = max(r, rp * (1 + 1e-9))  # QAWS may sample the end points, where this is 0/0
        return mt * (2 / r - (1 - e0) / rp) - mt * rp * (1 + e0) / r**2

    if e0 < 1 and r0 >= rp * (1 + e0) / (1 - e0) * (1 - 1e-12):
        apo = rp * (1 + e0) / (1 - e0)
        inside = (rp * (1 + 1e-9), apo * (1 - 1e-9))
        val, _ = integrate.quad(lambda r: np.sqrt((np.clip(r, *inside) - rp)
                                                  * (apo - np.clip(r, *inside))
                                                  / rdot2(np.clip(r, *inside))), rp, apo,
                                weight="alg", wvar=(-0.5, -0.5), epsabs=0, epsrel=1e-12)
    else:
        val, _ = integrate.quad(lambda r: np.sqrt(max(r - rp, rp * 1e-9) / rdot2(r)), rp, r0,
                                weight="alg", wvar=(-0.5, 0.0), epsabs=0, epsrel=1e-12)
    return float(val)


def _stars(iname: str, d: Path) -> tuple[scio.Pos, scio.Pos]:
    files = ("pos.sph",) if iname == "hy1" else ("pos.sph", "pos2.sph")
    d.mkdir(parents=True, exist_ok=True)
    for f in files:
        shutil.copy(INPUTS / iname / f, d / f)
    p1 = scio.read_pos(d / "pos.sph")
    return p1, scio.read_pos(d / files[-1])


CASES = [  # (setup, RP, E0, SEP0, how the start is chosen)
    ("hy1", 2.5, 0.5, 0.0, "undisturbed"),
    ("hy1", 2.5, 0.5, 4.0, "given"),
    ("hy1", 2.0, 0.2, 0.0, "apocentre"),     # apocentre 3 R, closer than undisturbed
    ("hy1", 2.5, 0.0, 0.0, "apocentre"),     # a circular orbit starts at RP
    ("hy1", 0.5, 1.0, 0.0, "undisturbed"),   # parabolic
    ("hyq", 0.5, 1.8, 0.0, "undisturbed"),   # hyperbolic, unequal stars
    ("hy1", 7.0, 1.5, 0.0, "periastron"),    # a wide fly-by starts at periastron
]


# Validation V109 (README)
@pytest.mark.parametrize("iname,rp,e0,sep0,how", CASES)
def test_kepler_orbit_start(tmp_path: Path, iname: str, rp: float, e0: float, sep0: float,
                            how: str) -> None:
    """The placed stars: separation on the diagonal (given, or the undisturbed start clipped to
    [RP, apocentre]), zero total momentum, and the two-body energy, angular momentum,
    eccentricity and periastron of the orbit of RP and E0."""
    p1, p2 = _stars(iname, tmp_path)
    m1, m2 = p1.total_mass, p2.total_mass
    mt = m1 + m2
    b = build(tmp_path, iname, n=p1.n, ngr=0, nrelax=0, trelax=0.0, sep0=sep0, rp=rp, e0=e0,
              vpeak=0.0, tf=1.0)
    r0 = sep0 if how == "given" else expected_start(m1, m2, star_radius(p1), star_radius(p2),
                                                    rp, e0)
    # `starcrash init` and the NGR = 1 box check place the stars where the core does
    run = inputs.RunInput(tf=1.0, gam=2.0, nnopt=48, n=p1.n, rp=rp, e0=e0, sep0=sep0)
    assert setup_dialog.encounter_start(run, p1, p2 if iname == "hyq" else None) == \
        pytest.approx(r0, rel=1e-12)
    if how == "apocentre":
        assert r0 == pytest.approx(rp * (1 + e0) / (1 - e0), rel=1e-14)
    if how == "periastron":
        assert r0 == rp
    dr, dv = b.com(2) - b.com(1), b.comv(2) - b.comv(1)
    np.testing.assert_allclose(dr, r0 * np.ones(3) / SQ3, atol=1e-12)
    np.testing.assert_allclose((b.m[:, None] * b.vel).sum(axis=0), 0.0, atol=1e-12)
    eps, ell, ecc = relative_elements(dr, dv, mt)
    assert eps == pytest.approx(-mt * (1 - e0) / (2 * rp), abs=1e-12)
    assert ell == pytest.approx(np.sqrt(mt * rp * (1 + e0)), rel=1e-12)
    assert ecc == pytest.approx(e0, abs=1e-7)   # sqrt of 1 + (round-off) at e0 = 0
    assert ell**2 / (mt * (1 + ecc)) == pytest.approx(rp, rel=1e-7)
    radial = float(dr @ dv)
    if r0 in (rp, rp * (1 + e0) / (1 - e0) if e0 < 1 else -1.0):
        assert abs(radial) < 1e-9 * np.linalg.norm(dr) * np.linalg.norm(dv)
    else:
        assert radial < 0  # approaching


def _kepler_folder(d: Path, rp: float, e0: float, tf: float, sep0: float = 0.0) -> Path:
    shutil.copytree(INPUTS / "hy1", d)
    text = (d / "sph.input").read_text()
    for name, value in (("TF", tf), ("DTOUT", tf), ("RP", rp), ("SEP0", sep0), ("VPEAK", 0.0)):
        text = re.sub(rf"\b{name}= [-0-9.eE+]+", f"{name}= {value!r}", text)
    (d / "sph.input").write_text(text.replace(" &END", f" E0= {e0!r} ,\n &END"))
    return d


# Validation V109 (README)
@pytest.mark.parametrize("rp,e0", [(2.5, 0.5), (0.5, 1.0), (0.5, 1.8), (2.0, 0.2)])
def test_kepler_orbit_log(tmp_path: Path, rp: float, e0: float) -> None:
    """starcrash.x reports the orbit, the chosen start and the point-mass time to periastron;
    the time agrees with a quadrature of dt = dr/|dr/dt| along the orbit; SEP0 of the dumps'
    header is the separation the run starts at."""
    d = _kepler_folder(tmp_path / "run", rp, e0, 1e-3)
    proc = run_exe(d, nranks=1)
    assert proc.returncode == 0, proc.stdout[-2000:]
    m = re.search(r"hy1: SEP0=\s*(\S+) \((\w+); tide/surface gravity\s*(\S+)\)", proc.stdout)
    assert m, proc.stdout[-2000:]
    r0, how, tide = float(m.group(1)), m.group(2), float(m.group(3))
    assert how == ("apocentre" if e0 == 0.2 else "undisturbed")
    if how == "undisturbed":
        assert tide == pytest.approx(TIDE_START, rel=1e-3)
    else:
        assert tide > TIDE_START
    t = re.search(r"point-mass periastron at t=\s*(\S+)", proc.stdout)
    p = scio.read_pos(d / "pos.sph")
    mt = 2 * p.total_mass
    assert float(t.group(1)) == pytest.approx(time_to_periastron(mt, rp, e0, r0), rel=1e-5)
    dump = scio.read_dump(d / "out000.sph")
    assert float(dump.sep0) == pytest.approx(r0, rel=1e-6)   # float32 header


# Validation V109 (README)
def test_bound_orbit_follows_kepler(tmp_path: Path) -> None:
    """Two relaxed stars on the bound orbit RP = 2.5, E0 = 0.5 from the undisturbed start
    (5.19 R): the centre-of-mass separation follows Kepler's equation while the tides are weak
    (to t = 4, r > 3.8 R), and the orbit's eccentricity and periastron hold."""
    d = _kepler_folder(tmp_path / "run", 2.5, 0.5, 4.0)
    proc = run_exe(d, nranks=2)
    assert proc.returncode == 0, proc.stdout[-2000:]
    dump = scio.read_dump(d / "out000.sph")
    m = np.asarray(dump.am, float)
    mt = m.sum()
    com = scio.read_com(d / "com.sph")
    c = np.column_stack([com[k] for k in com.dtype.names])
    t, dr, dv = c[:, 0], c[:, 7:10] - c[:, 1:4], c[:, 10:13] - c[:, 4:7]
    r = np.linalg.norm(dr, axis=1)
    r0 = float(re.search(r"hy1: SEP0=\s*(\S+)", proc.stdout).group(1))
    a, e = 2.5 / 0.5, 0.5
    n = np.sqrt(mt / a**3)
    ecc0 = -np.arccos((1 - r0 / a) / e)
    mean = ecc0 - e * np.sin(ecc0) + n * t
    ecc = mean.copy()
    for _ in range(60):
        ecc -= (ecc - e * np.sin(ecc) - mean) / (1 - e * np.cos(ecc))
    rk = a * (1 - e * np.cos(ecc))
    assert t[-1] > 3.9 and len(t) > 50
    # measured: 8e-6 at t = 0.5, 6.8e-4 at t = 4 (the tides grow as r^-3)
    assert np.max(np.abs(r - rk)) < 1.5e-3
    assert np.max(np.abs(r - rk)[t < 2]) < 5e-5
    # the last row follows the step shortened to end at TF: left out of the elements
    elements = np.array([relative_elements(dr[k], dv[k], mt) for k in range(len(t) - 1)])
    assert np.max(np.abs(elements[:, 2] - 0.5)) < 2e-3
    assert np.max(np.abs(elements[:, 1] ** 2 / (mt * (1 + elements[:, 2])) - 2.5)) < 5e-3


# Validation V109 (README)
def test_kepler_orbit_bad_input(tmp_path: Path) -> None:
    """VPEAK with E0 refused by the readers; SEP0 off the orbit (below RP, beyond a bound orbit's
    apocentre) refused by the setup; each with one line naming the variable."""
    p1, _ = _stars("hy1", tmp_path)
    run = inputs.RunInput(tf=1.0, gam=2.0, nnopt=48, n=p1.n, rp=0.5, e0=0.5, vpeak=0.3,
                          sep0=0.0, ngr=2, xgrlim=3.0, ygrlim=3.0, zgrlim=3.0)
    with pytest.raises(inputs.InputError, match=r"VPEAK=0.3 must be 0 for INAME 'hy1' with "
                                                r"E0=0.5"):
        inputs.validate(run, "sph.input", iname="hy1")
    with pytest.raises(inputs.InputError, match=r"SEP0=0.0 must be > 0 for INAME 'hy1'"):
        inputs.validate(inputs.RunInput(**{**run.as_dict(), "e0": -1.0}), "sph.input",
                        iname="hy1")
    inputs.validate(inputs.RunInput(**{**run.as_dict(), "vpeak": 0.0}), "sph.input", iname="hy1")
    base = dict(n=p1.n, ngr=0, nrelax=0, trelax=0.0, vpeak=0.0, tf=1.0)
    ierr, msg = start(tmp_path, "hy1", **base, rp=1.0, e0=0.5, sep0=5.0)
    assert ierr != 0 and "SEP0" in msg and "apocentre" in msg
    ierr, msg = start(tmp_path, "hy1", **base, rp=1.0, e0=1.2, sep0=0.5)
    assert ierr != 0 and "SEP0" in msg and "must be >= RP" in msg


# Validation V109 (README)
def test_init_writes_a_kepler_orbit(tmp_path: Path) -> None:
    """`starcrash init --setup hy1 --e0`: E0 written with VPEAK = 0 and SEP0 = 0 (the start
    chosen by the setup, reported by the summary as the core chooses it); the folder runs;
    --vpeak with --e0, a SEP0 beyond the apocentre and --e0 for a corotating binary refused with
    one line, nothing written."""
    pos = str(INPUTS / "hy1" / "pos.sph")
    d = tmp_path / "kep"
    proc = run_cli(["init", str(d), "--setup", "hy1", "--pos", pos, "--rp", "2.5", "--e0", "0.5",
                    "--tf", "0.05"])
    assert proc.returncode == 0, proc.stderr
    run = inputs.read_input(d / "sph.input")
    assert (run.e0, run.vpeak, run.sep0, run.rp) == (0.5, 0.0, 0.0, 2.5)
    chosen = float(re.search(r"starting at SEP0 = (\S+)", proc.stdout).group(1))
    done = run_cli(["run", str(d)])
    assert done.returncode == 0, done.stderr[-2000:]
    assert float(scio.read_dump(d / "out000.sph").sep0) == pytest.approx(chosen, rel=1e-3)
    for args, words in (
            (["--setup", "hy1", "--pos", pos, "--rp", "2.5", "--e0", "0.5", "--vpeak", "0.3"],
             "--vpeak and --e0 both given"),
            (["--setup", "hy1", "--pos", pos, "--rp", "1", "--e0", "0.5", "--sep0", "5"],
             "must be <= the apocentre"),
            (["--setup", "2cs", "--e0", "0.5"], "--e0 is only for the hyperbolic setups")):
        bad = tmp_path / "bad"
        proc = run_cli(["init", str(bad), *args])
        lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
        assert proc.returncode == 2 and len(lines) == 1 and words in lines[0], proc.stderr
        assert not bad.exists() or not any(bad.iterdir())
