"""BDS radiation reaction (spec §7), GWOUT (§10.7) and the waveform tools (starcrash.gw).

Physics runs: inputs/gw_inspiral (two relaxed n = 1 stars, 2 x 1961 particles, a = 4R,
NRELAX = 2 to t = 0.5, then dynamical with SOL = 2.3 to t = 37, i.e. more than two GW
periods), once with NGRAVRAD = 1 and once with NGRAVRAD = 0. The NGRAVRAD = 0 twin has the
same initial conditions, the same slight eccentricity and the same (small) SPH/mesh energy
drift, so the differences between the two runs isolate the effect of radiation reaction.
Comparisons are means over whole GW periods (the orbit is slightly eccentric and the
Newtonian energy of the BDS variables oscillates at twice the orbital frequency).

Tolerances (measured in session 5 on the current tree; README Validation V41-V44):
* h+, hx from gwdata.sph vs the point-mass formula -(4 m1 m2/a)(cos, sin) 2 alpha: deviation
  at most 5 % and on average 3 % of the amplitude (measured 3.4 %, 1.9 %), mean amplitude
  ratio within 2 % (measured 1.009; the stars are tidally deformed, not points);
* L from the run's own quadrupole vs (32/5) mu^2 a^4 Omega^6/c^5 at the run's a(t): 12 %
  (measured +2.4 % over the first GW period, +5.1 % over the last; tidal quadrupole and
  eccentricity);
* energy lost (run minus twin) vs the time integral of that L: 12 % (measured -2.3 %);
* separation shrinkage (run minus twin) vs Peters: 10 % (measured +0.15 % for the mean over
  the run, +1.6 % for a fitted amplitude, with the epicyclic wobble fitted out; fitted rate
  -0.00689 against -0.00679).
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from corehelp import REPO, run_cli, run_exe
from starcrash import gw
from starcrash import io as scio

EXAMPLE = REPO / "inputs" / "gw_inspiral"
M1 = M2 = 1.0


def _example_copy(dest: Path, **changes: str) -> Path:
    """Copy inputs/gw_inspiral to dest, replacing 'NAME= value' entries of sph.input."""
    dest.mkdir(parents=True)
    for name in ("sph.input", "sph.init", "pos.sph"):
        shutil.copy(EXAMPLE / name, dest / name)
    text = (dest / "sph.input").read_text()
    for key, value in changes.items():
        text, count = re.subn(rf"(?m)^ {key.upper()}= [^,]*,", f" {key.upper()}= {value} ,", text)
        assert count == 1, key
    (dest / "sph.input").write_text(text)
    return dest


def _sol() -> float:
    m = re.search(r"SOL= *([0-9.Ee+-]+)", (EXAMPLE / "sph.input").read_text())
    assert m
    return float(m.group(1))


@pytest.fixture(scope="module")
def inspiral(tmp_path_factory) -> dict[str, Path]:
    """The example with radiation reaction and its NGRAVRAD = 0 twin (2 ranks each)."""
    base = tmp_path_factory.mktemp("gw")
    runs = {"rr": _example_copy(base / "rr", dtout="0.0"),
            "twin": _example_copy(base / "twin", dtout="0.0", ngravrad="0")}
    for name, folder in runs.items():
        res = run_exe(folder, nranks=2, timeout=600)
        assert res.returncode == 0, f"{name}: {res.stdout[-3000:]}\n{res.stderr[-3000:]}"
        (folder / "stdout.txt").write_text(res.stdout)
    return runs


def _whole_periods(t: np.ndarray, period: float, last: bool = True) -> np.ndarray:
    """Mask of the last (or first) whole GW period of the time samples t."""
    if last:
        return t >= t[-1] - period
    return t <= t[0] + period


def _gw_period(a: float) -> float:
    return np.pi / np.sqrt((M1 + M2) / a**3)


# ---------------------------------------------------------------------------------------------
# starcrash.gw on synthetic data: a rigidly rotating pair of point masses
# ---------------------------------------------------------------------------------------------


def _pair_gwdata(a: float, t: np.ndarray) -> np.recarray:
    """I''_ij of two point masses on a circular orbit (x-y plane), plus a trace term."""
    om = np.sqrt((M1 + M2) / a**3)
    mu = M1 * M2 / (M1 + M2)
    c2, s2 = np.cos(2 * om * t), np.sin(2 * om * t)
    k = -2.0 * mu * a**2 * om**2          # I = mu a^2 (cos^2, sin cos; sin^2) -> I''
    trace = 0.37                          # an isotropic (pressure-like) part: must drop out
    cols = dict(t=t, ixx=k * c2 + trace, iyy=-k * c2 + trace, izz=np.full_like(t, trace),
                ixy=k * s2, iyz=np.zeros_like(t), ixz=np.zeros_like(t))
    return np.rec.fromarrays([cols[c] for c in scio.GWDATA_COLUMNS], names=scio.GWDATA_COLUMNS)


def test_pair_waveforms_match_point_mass_formula():
    a = 3.0
    om = np.sqrt((M1 + M2) / a**3)
    t = np.linspace(0.0, 4 * np.pi / om, 4001)
    data = _pair_gwdata(a, t)
    amp = gw.point_mass_hplus_amplitude(M1, M2, a)
    assert amp == pytest.approx(4 * M1 * M2 / a)
    _, hp, hx = gw.waveforms(data, "z")
    np.testing.assert_allclose(hp, -amp * np.cos(2 * om * t), atol=1e-12 * amp)
    np.testing.assert_allclose(hx, -amp * np.sin(2 * om * t), atol=1e-12 * amp)
    # edge-on along x: h+ = I''yy - I''zz (half the amplitude, no cross polarisation)
    _, hp, hx = gw.waveforms(data, "x")
    np.testing.assert_allclose(hp, 0.5 * amp * np.cos(2 * om * t), atol=1e-12 * amp)
    np.testing.assert_allclose(hx, 0.0, atol=1e-12 * amp)
    # r h c^2/(G M) scaling
    _, hps, _ = gw.waveforms(data, "z", mass=2.0, sol=3.0)
    _, hp, _ = gw.waveforms(data, "z")
    np.testing.assert_allclose(hps, hp / (2.0 * 9.0))
    # luminosity of the pair: (32/5) mu^2 a^4 Omega^6 / c^5, constant in time
    tl, lum = gw.luminosity(data, sol=2.0)
    expect = gw.point_mass_luminosity(M1, M2, a, 2.0)
    assert expect == pytest.approx(32 / 5 * 0.25 * a**4 * om**6 / 32.0)
    np.testing.assert_allclose(lum[1:-1], expect, rtol=3e-5)   # O((2 Omega dt)^2)
    np.testing.assert_allclose(lum[[0, -1]], expect, rtol=1e-4)   # one-sided ends
    assert gw.peters_dadt(M1, M2, a, 2.0) == pytest.approx(-64 / 5 * 2 / (32 * a**3))


def test_observer_triads_are_right_handed():
    for direction in ("x", "y", "z", "-x", "-y", "-z", (1.0, 2.0, -0.5), (0, 0, 3.0)):
        e1, e2 = gw.observer_triad(direction)
        n = np.cross(e1, e2)
        if isinstance(direction, str):
            want = np.zeros(3)
            want["xyz".index(direction[-1])] = -1.0 if direction.startswith("-") else 1.0
        else:
            want = np.asarray(direction, float) / np.linalg.norm(direction)
        np.testing.assert_allclose(n, want, atol=1e-14)
        assert abs(np.dot(e1, e2)) < 1e-14
    with pytest.raises(gw.GWError, match="observer direction"):
        gw.observer_triad("w")
    with pytest.raises(gw.GWError, match="observer direction"):
        gw.observer_triad((0.0, 0.0, 0.0))


# ---------------------------------------------------------------------------------------------
# The real runs
# ---------------------------------------------------------------------------------------------


# Validation V41 (README)
def test_gwdata_matches_point_mass_waveform(inspiral):
    """NGRAVRAD = 0 twin: r h+, r hx from GWOUT = -(4 m1 m2/a)(cos, sin) 2 alpha (biout)."""
    folder = inspiral["twin"]
    data = scio.read_gwdata(folder / "gwdata.sph")
    bi = scio.read_biout(folder / "biout.sph")
    assert len(data) == len(bi) > 300
    np.testing.assert_allclose(data.t, bi.t, rtol=1e-5)   # biout.sph has 7 digits
    _, hp, hx = gw.waveforms(data, "z")
    amp = 4 * M1 * M2 / bi.r12
    err = np.hypot(hp + amp * np.cos(2 * bi.alpha), hx + amp * np.sin(2 * bi.alpha))
    assert np.max(err / amp) < 0.05 and np.mean(err / amp) < 0.03     # measured 3.4 %, 1.9 %
    assert np.mean(np.hypot(hp, hx) / amp) == pytest.approx(1.0, abs=0.02)   # measured 1.009


# Validation V45 (README)
def test_radiation_reaction_starts_after_relaxation_and_initgr_delay(inspiral):
    rr, twin = inspiral["rr"], inspiral["twin"]
    out = (rr / "stdout.txt").read_text()
    off = out.index("MAIN: relaxation off")
    assert "DOQGRAV" not in out[:off]                      # off during relaxation
    initgr = [int(m) for m in re.findall(r"DOQGRAV: dJz/dt=.*INITGR=(\d+)", out)]
    assert initgr[:4] == [1, 2, 3, 3] and set(initgr[2:]) == {3}
    freac = re.findall(r"DOQGRAV: FREAC star 1:(.*)", out)
    first3 = [np.abs(np.array(line.split(), float)).max() for line in freac[:3]]
    assert first3[0] == 0 and first3[1] == 0 and first3[2] > 0
    assert "DOQGRAV" not in (twin / "stdout.txt").read_text()
    # the history of the two runs is identical until the third DOQGRAV step
    e_rr = (rr / "energy.sph").read_text().splitlines()
    e_tw = (twin / "energy.sph").read_text().splitlines()
    t_dyn = scio.read_gwdata(rr / "gwdata.sph").t[0]     # first dynamical step
    times = np.array([float(line.split()[0]) for line in e_rr])
    k = int(np.searchsorted(times, t_dyn))               # row of the 1st DOQGRAV step
    assert e_rr[:k + 2] == e_tw[:k + 2]
    assert e_rr[k + 2] != e_tw[k + 2]
    # gwdata.sph (and biout.sph) begin with the dynamical phase (NRELAX = 0)
    assert t_dyn >= 0.5 and t_dyn == pytest.approx(scio.read_biout(rr / "biout.sph").t[0])


def _twin_on(t: np.ndarray, t_twin: np.ndarray, v_twin: np.ndarray) -> np.ndarray:
    return np.interp(t, t_twin, v_twin)


# Validation V43, V44 (README)
def test_luminosity_and_energy_loss(inspiral):
    rr, twin = inspiral["rr"], inspiral["twin"]
    sol = _sol()
    data = scio.read_gwdata(rr / "gwdata.sph")
    bi = scio.read_biout(rr / "biout.sph")
    tl, lum = gw.luminosity(data, sol)
    tl, lum = tl[:-1], lum[:-1]          # the last step is clipped at TF (one-sided)
    a = np.interp(tl, bi.t, bi.r12)
    lpm = np.array([gw.point_mass_luminosity(M1, M2, ak, sol) for ak in a])
    period = _gw_period(a[0])
    assert tl[-1] - tl[0] >= 2 * period
    for last in (False, True):
        m = _whole_periods(tl, period, last)
        ratio = np.mean(lum[m]) / np.mean(lpm[m])
        assert abs(ratio - 1) < 0.12, (last, ratio)
    # energy: run minus twin (removes the shared SPH drift) against -int L dt
    e_rr, e_tw = scio.read_energy(rr / "energy.sph"), scio.read_energy(twin / "energy.sph")
    t0 = tl[0]
    m = e_rr.t >= t0
    te = e_rr.t[m]
    de = (e_rr.etot[m] - e_rr.etot[m][0]) - (_twin_on(te, e_tw.t, e_tw.etot)
                                            - _twin_on(np.array([t0]), e_tw.t, e_tw.etot)[0])
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (lum[1:] + lum[:-1]) * np.diff(tl))])
    lost = np.interp(te, tl, cum)
    w = _whole_periods(te[te <= tl[-1]], period)
    ratio = np.mean(-de[te <= tl[-1]][w]) / np.mean(lost[te <= tl[-1]][w])
    assert abs(ratio - 1) < 0.12, ratio


# Validation V42 (README)
def test_inspiral_at_the_peters_rate(inspiral):
    rr, twin = inspiral["rr"], inspiral["twin"]
    sol = _sol()
    b_rr, b_tw = scio.read_biout(rr / "biout.sph"), scio.read_biout(twin / "biout.sph")
    t, a = b_rr.t, b_rr.r12
    da = a - _twin_on(t, b_tw.t, b_tw.r12)   # eccentric wobble and tides cancel
    # Peters for a circular orbit: a^4 = a0^4 - (256/5) m1 m2 (m1+m2) (t - t0)/c^5, with a0
    # the twin's mean separation over its first GW period (the unperturbed orbit)
    first = _whole_periods(b_tw.t, _gw_period(b_tw.r12[0]), last=False)
    a0 = np.mean(b_tw.r12[first])
    ap = (a0**4 - 256 / 5 * M1 * M2 * (M1 + M2) * (t - t[0]) / sol**5) ** 0.25 - a0
    # The abrupt switch-on leaves an epicyclic wobble of da at the orbital frequency (the
    # separation first lags the trend, then overshoots): the run spans one orbit = two GW
    # periods, over which the wobble averages out.
    tt = t - t[0]
    assert tt[-1] >= 2 * _gw_period(a0)
    ratio = np.mean(da) / np.mean(ap)
    assert abs(ratio - 1) < 0.10, ratio                  # measured 1.00
    assert da[-1] < -0.2                                 # a visible inspiral
    # fit da = k (Peters) + wobble + const, and da = rate t + wobble + const
    om = np.sqrt((M1 + M2) / a0**3)
    wobble = [np.cos(om * tt), np.sin(om * tt), np.ones_like(tt)]
    k = np.linalg.lstsq(np.column_stack([ap, *wobble]), da, rcond=None)[0][0]
    assert abs(k - 1) < 0.10, k                          # measured 1.016
    rate = np.linalg.lstsq(np.column_stack([tt, *wobble]), da, rcond=None)[0][0]
    assert rate == pytest.approx(ap[-1] / tt[-1], rel=0.10)   # measured -0.00689 vs -0.00679
    assert rate == pytest.approx(gw.peters_dadt(M1, M2, a0, sol), rel=0.15)


def test_gw_command_writes_png(inspiral):
    folder = inspiral["rr"]
    res = run_cli(["gw", str(folder), "--axis", "z"], timeout=120)
    assert res.returncode == 0, res.stderr
    png = folder / "gw.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "mean GW luminosity" in res.stdout
    res = run_cli(["gw", str(folder / "nowhere")], timeout=60)
    assert res.returncode == 2 and "gwdata.sph: not found" in res.stderr


# Validation V46 (README)
def test_same_answer_on_any_number_of_ranks(tmp_path):
    """A short run with radiation reaction on 1, 2 and 3 ranks."""
    hist = {}
    for nr in (1, 2, 3):
        folder = _example_copy(tmp_path / f"r{nr}", tf="1.2", dtout="0.0")
        res = run_exe(folder, nranks=nr, timeout=300)
        assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
        assert "INITGR=3" in res.stdout
        hist[nr] = (np.loadtxt(folder / "energy.sph"), np.loadtxt(folder / "gwdata.sph"))
    for nr in (2, 3):
        for k in range(2):
            assert hist[nr][k].shape == hist[1][k].shape
            np.testing.assert_allclose(hist[nr][k], hist[1][k], rtol=2e-6, atol=1e-9)


# Validation V42 (README)
def test_inspiral_with_the_gravity_of_ngradh1(tmp_path):
    """The same inspiral and twin with NGRADH = 1 (grad-h SPH and its kernel-softened gravity;
    the reaction force still comes from the CIC mesh's tidal tensor and BDS potential): the
    separation shrinks at the Peters rate as well (measured 0.987 for the mean over the orbit)."""
    runs = {"rr": _example_copy(tmp_path / "rr", dtout="0.0"),
            "twin": _example_copy(tmp_path / "twin", dtout="0.0", ngravrad="0")}
    for name, folder in runs.items():
        text = (folder / "sph.input").read_text()
        (folder / "sph.input").write_text(text.replace(" &END", " NGRADH= 1 ,\n &END"))
        res = run_exe(folder, nranks=2, timeout=900)
        assert res.returncode == 0, f"{name}: {res.stdout[-3000:]}\n{res.stderr[-3000:]}"
    b_rr = scio.read_biout(runs["rr"] / "biout.sph")
    b_tw = scio.read_biout(runs["twin"] / "biout.sph")
    t = b_rr.t
    da = b_rr.r12 - _twin_on(t, b_tw.t, b_tw.r12)
    first = _whole_periods(b_tw.t, _gw_period(b_tw.r12[0]), last=False)
    a0 = np.mean(b_tw.r12[first])
    sol = _sol()
    ap = (a0**4 - 256 / 5 * M1 * M2 * (M1 + M2) * (t - t[0]) / sol**5) ** 0.25 - a0
    assert t[-1] - t[0] >= 2 * _gw_period(a0)
    assert abs(np.mean(da) / np.mean(ap) - 1) < 0.10
    assert da[-1] < -0.2
