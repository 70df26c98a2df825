"""Tests of starcrash.io against the files written by StarCrash 1.0 (shared/reference)."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from conftest import require_program
from starcrash import io as scio
from starcrash.inputs import read_input

# (folder, file) of every reference dump, with N and NLEFT known from the README.
DUMPS = [
    ("1em", "out000.sph", 4000, 4000), ("1em", "out010.sph", 4000, 4000),
    ("1es", "out000.sph", 7803, 7803), ("1es", "out005.sph", 7803, 7803),
    ("1es", "out010.sph", 7803, 7803), ("1es", "restart.sph", 7803, 7803),
    ("2cr", "out000.sph", 15606, 7803), ("2cr", "out008.sph", 15606, 7803),
    ("2cs", "out000.sph", 7860, 3930), ("2cs", "out004.sph", 7860, 3930),
    ("2cs", "out008.sph", 7860, 3930),
    ("dyn1es", "out015.sph", 7803, 7803),
    ("dyn1es", "restart_input_from_1es_out010.sph", 7803, 7803),
    ("dyn1es_av2", "out015.sph", 7803, 7803),
    ("hy1_ngr2", "out000.sph", 15606, 7803), ("hy1_ngr2", "out006.sph", 15606, 7803),
    ("hy1_ngr2", "out012.sph", 15606, 7803),
]
DUMP_IDS = [f"{d}/{f}" for d, f, _, _ in DUMPS]

HISTORY = [  # (folder, file, reader, columns, width, digits)
    (d, f, *spec)
    for d in ("1em", "1es", "2cr", "2cs", "dyn1es", "dyn1es_av2", "hy1_ngr2")
    for f, spec in (
        ("energy.sph", (scio.read_energy, scio.ENERGY_COLUMNS, 15, 7)),
        ("com.sph", (scio.read_com, scio.COM_COLUMNS, 15, 7)),
        ("spin.sph", (scio.read_spin, scio.SPIN_COLUMNS, 15, 7)),
        ("biout.sph", (scio.read_biout, scio.BIOUT_COLUMNS, 14, 6)),
        ("gwdata.sph", (scio.read_gwdata, scio.GWDATA_COLUMNS, 15, 7)),
    )
]


def _existing_history(reference_dir: Path):
    return [h for h in HISTORY if (reference_dir / h[0] / h[1]).is_file()]


def _input_for(folder: str, name: str) -> str:
    """The sph.input that describes the run which wrote the dump."""
    if name.startswith("restart_input_from_1es"):
        return "1es"
    return folder


# ------------------------------------------------------------------------------ dumps: reading


# Validation V51 (README)
@pytest.mark.parametrize("folder,name,n,nleft", DUMPS, ids=DUMP_IDS)
def test_reference_dump_reads(reference_dir, folder, name, n, nleft):
    path = reference_dir / folder / name
    d = scio.read_dump(path)
    assert (d.n, d.nleft) == (n, nleft)
    assert d.realsize == 4 and d.byteorder == "<"
    assert path.stat().st_size == scio.dump_nbytes(n, 4) == 172 + 92 * n
    for f in scio.PARTICLE_FIELDS:
        arr = getattr(d, f)
        assert arr.shape == (n,) and arr.dtype == np.float64, f
        assert np.all(np.isfinite(arr)), f
    # 1em: the original renormalised with a float32 sum (0.999973), so its float64 sum is
    # 1 + 2.7e-5; the lattice runs are within 5e-6.
    tol = 3e-5 if folder == "1em" else 1e-5
    assert abs(float(np.sum(d.am[:nleft])) - 1.0) < tol  # star 1 has AMNS = 1
    assert abs(d.total_mass - (1.0 if nleft == n else 2.0)) < 2 * tol
    assert np.all(d.am > 0) and np.all(d.hp > 0) and np.all(d.rho > 0)
    assert d.q2.shape == (6,)
    assert d.pos.shape == (n, 3) and np.array_equal(d.pos[:, 2], d.z)

    run = read_input(reference_dir / _input_for(folder, name) / "sph.input")
    f32 = np.float32
    assert d.nnopt == run.nnopt
    assert d.nav == run.nav and d.ngr == run.ngr
    for key in ("hmin", "hmax", "gam", "sep0", "tf", "dtout", "alpha", "beta", "eta2",
                "xgrlim", "ygrlim", "zgrlim", "sol"):
        assert getattr(d, key) == f32(getattr(run, key)), key
    assert d.ngravrad == run.ngravrad
    if run.ngr == 1:  # the box is only overwritten for NGR > 1 (spec §6.1)
        for key in ("xgrmin", "xgrmax", "ygrmin", "ygrmax", "zgrmin", "zgrmax"):
            assert getattr(d, key) == f32(getattr(run, key)), key
    else:  # NGR = 2: the box is the particle extent
        assert d.xgrmin == pytest.approx(d.x.min(), abs=1e-6)
        assert d.zgrmax == pytest.approx(d.z.max(), abs=1e-6)
    relaxing = (run.nrelax, f32(run.trelax))
    if d.t < run.treloff:
        assert (d.nrelax, d.trelax) == relaxing
    elif d.t < run.treloff + run.dtout:
        # MAIN switches relaxation off after OUTPUT of the first step with T >= TRELOFF (§8.7)
        assert (d.nrelax, d.trelax) in (relaxing, (0, 0.0))
    else:
        assert (d.nrelax, d.trelax) == (0, 0.0)
    # Time and dump number (spec §10.1): outNNN holds T >= NNN*DTOUT, the last one T = TF.
    assert 0 < d.t <= d.tf
    if name.startswith("out"):
        nnn = int(name[3:6])
        assert d.nout == nnn
        assert d.t >= np.float32(nnn * d.dtout) - 1e-6
        if nnn == 0:
            assert d.nit == 1


def test_dump_fields_agree_with_energy_history(reference_dir):
    """Field order check: W and U recomputed from out010 equal energy.sph's last line."""
    d = scio.read_dump(reference_dir / "1es" / "out010.sph")
    e = scio.read_energy(reference_dir / "1es" / "energy.sph")
    assert e.t[-1] == np.float32(d.t)
    w = 0.5 * np.sum(d.am * d.grpot)
    u = np.sum(d.am * d.a * d.rho ** (d.gam - 1.0)) / (d.gam - 1.0)
    assert w == pytest.approx(e.epot[-1], rel=2e-6)
    assert u == pytest.approx(e.eint[-1], rel=2e-6)
    assert w == pytest.approx(-0.754817, abs=2e-6)


# ------------------------------------------------------------------------------ dumps: writing


# Validation V51 (README)
@pytest.mark.parametrize("folder,name,n,nleft", DUMPS, ids=DUMP_IDS)
def test_reference_dump_roundtrip_bit_identical(reference_dir, tmp_path, folder, name, n, nleft):
    src = reference_dir / folder / name
    d = scio.read_dump(src)
    out = tmp_path / name
    scio.write_dump(out, d)
    assert out.read_bytes() == src.read_bytes()
    # no temporary file left behind; the checksum file beside the dump
    assert sorted(os.listdir(tmp_path)) == [name, name + ".sha256"]
    assert scio.verify_checksum(out)


# Validation V51 (README)
@pytest.mark.parametrize("realsize,byteorder", [(8, ">"), (8, "<"), (4, ">")])
def test_dump_layout_roundtrips(reference_dir, tmp_path, realsize, byteorder):
    src = reference_dir / "2cs" / "out008.sph"
    d = scio.read_dump(src)
    out = tmp_path / "wide.sph"
    scio.write_dump(out, d, realsize=realsize, byteorder=byteorder)
    raw = out.read_bytes()
    assert len(raw) == scio.dump_nbytes(d.n, realsize)
    big = byteorder == ">"
    first = int.from_bytes(raw[:4], "big" if big else "little")
    assert first == (148 if realsize == 4 else 256)
    e = scio.read_dump(out)
    assert (e.realsize, e.byteorder) == (realsize, byteorder)
    for f in scio.PARTICLE_FIELDS:
        assert np.array_equal(getattr(e, f), getattr(d, f)), f
    for f, _ in scio.HEADER_FIELDS:
        assert np.array_equal(getattr(e, f), getattr(d, f)), f
    # The record-level layout: particle markers 21*realsize.
    hdr = 4 + (40 + 27 * realsize) + 4
    marker = int.from_bytes(raw[hdr:hdr + 4], "big" if big else "little")
    assert marker == 21 * realsize
    # Writing it back in the legacy layout restores the original bytes.
    back = tmp_path / "back.sph"
    scio.write_dump(back, e, realsize=4, byteorder="<")
    assert back.read_bytes() == src.read_bytes()


def test_dump_float64_values_survive_8byte(tmp_path, reference_dir):
    d = scio.read_dump(reference_dir / "1em" / "out010.sph")
    d.x = d.x + 1e-12  # not representable in float32
    d.t = 10.000000000001
    out = tmp_path / "exact.sph"
    scio.write_dump(out, d, realsize=8)
    e = scio.read_dump(out)
    assert np.array_equal(e.x, d.x) and e.t == d.t
    scio.write_dump(out, d, realsize=4)
    e4 = scio.read_dump(out)
    assert np.array_equal(e4.x, d.x.astype(np.float32)) and e4.t == np.float32(10.0)


def test_write_dump_validates_and_keeps_old_file(tmp_copy, tmp_path):
    path = tmp_copy("1em/out010.sph")
    before = path.read_bytes()
    d = scio.read_dump(path)
    d.vx = d.vx[:-1]
    with pytest.raises(ValueError, match="vx"):
        scio.write_dump(path, d)
    d = scio.read_dump(path)
    with pytest.raises(ValueError, match="realsize"):
        scio.write_dump(path, d, realsize=2)
    d.nleft = d.n + 1
    with pytest.raises(ValueError, match="NLEFT"):
        scio.write_dump(path, d)
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["out010.sph"]  # nothing written, no checksum file


def test_write_dump_from_scratch(tmp_path):
    n = 5
    arrays = {f: np.arange(n, dtype=np.float64) + k for k, f in enumerate(scio.PARTICLE_FIELDS)}
    d = scio.Dump(n=n, nnopt=48, nleft=3, t=0.5, gam=2.0, q2=np.arange(6.0), **arrays)
    out = tmp_path / "new.sph"
    scio.write_dump(out, d)
    assert out.stat().st_size == 172 + 92 * 5
    e = scio.read_dump(out)
    assert (e.n, e.nleft, e.t, e.gam) == (5, 3, 0.5, 2.0)
    assert np.array_equal(e.q2, np.arange(6.0))
    assert np.array_equal(e.grpot, arrays["grpot"])
    assert np.array_equal(e.particle_table()[:, 3], arrays["am"])


# ------------------------------------------------------------------------------ dumps: errors


def _patch(path: Path, offset: int, data: bytes) -> None:
    raw = bytearray(path.read_bytes())
    raw[offset:offset + len(data)] = data
    path.write_bytes(bytes(raw))


def _i4(v: int) -> bytes:
    return int(v).to_bytes(4, "little", signed=True)


def _one_line_error(exc_info, path: Path) -> str:
    msg = str(exc_info.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: ")
    assert isinstance(exc_info.value, ValueError)
    return msg[len(str(path)) + 2:]


def test_truncated_dump(tmp_copy):
    path = tmp_copy("1es/out010.sph")
    path.write_bytes(path.read_bytes()[:700000])
    with pytest.raises(scio.DumpError) as ei:
        scio.read_dump(path)
    assert _one_line_error(ei, path) == \
        "truncated: expected 718048 bytes for N=7803, found 700000"


def test_dump_with_trailing_bytes(tmp_copy):
    path = tmp_copy("1es/out010.sph")
    path.write_bytes(path.read_bytes() + b"\0" * 4)
    with pytest.raises(scio.DumpError) as ei:
        scio.read_dump(path)
    assert _one_line_error(ei, path) == \
        "trailing data: expected 718048 bytes for N=7803, found 718052"


def test_truncated_header(tmp_copy):
    path = tmp_copy("1es/out010.sph")
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(scio.DumpError) as ei:
        scio.read_dump(path)
    assert "truncated" in _one_line_error(ei, path)


@pytest.mark.parametrize("record", [2, 3, 5000, 7804])
def test_corrupted_particle_marker(tmp_copy, record):
    path = tmp_copy("1es/restart.sph", dest="restart.sph")
    start = 156 + (record - 2) * 92
    which = start if record % 2 else start + 88  # opening or closing marker
    _patch(path, which, _i4(83))
    with pytest.raises(scio.DumpError) as ei:
        scio.read_dump(path)
    assert _one_line_error(ei, path).startswith(f"record {record}: bad record marker")


def test_corrupted_header_marker(tmp_copy):
    path = tmp_copy("1es/restart.sph")
    _patch(path, 152, _i4(147))
    with pytest.raises(scio.DumpError) as ei:
        scio.read_dump(path)
    assert _one_line_error(ei, path).startswith("record 1: bad record marker")


def test_corrupted_trailer_marker(tmp_copy):
    path = tmp_copy("1es/restart.sph")
    size = path.stat().st_size
    _patch(path, size - 4, _i4(9))
    with pytest.raises(scio.DumpError) as ei:
        scio.read_dump(path)
    assert _one_line_error(ei, path).startswith("record 7805: bad record marker")


def test_bad_trailer_n(tmp_copy):
    path = tmp_copy("1es/restart.sph")
    size = path.stat().st_size
    _patch(path, size - 12, _i4(5))
    with pytest.raises(scio.DumpError) as ei:
        scio.read_dump(path)
    assert _one_line_error(ei, path) == "trailer N=5 disagrees with header N=7803"


def test_bad_trailer_nleft(tmp_copy):
    path = tmp_copy("2cr/out008.sph")
    size = path.stat().st_size
    _patch(path, size - 8, _i4(15606))
    with pytest.raises(scio.DumpError) as ei:
        scio.read_dump(path)
    assert _one_line_error(ei, path) == "trailer NLEFT=15606 disagrees with header NLEFT=7803"


def test_header_n_zero(tmp_copy):
    path = tmp_copy("1es/out000.sph")
    _patch(path, 4, _i4(0))
    with pytest.raises(scio.DumpError) as ei:
        scio.read_dump(path)
    assert _one_line_error(ei, path) == "header N=0 must be >= 1"


def test_header_nleft_out_of_range(tmp_copy):
    path = tmp_copy("1es/out000.sph")
    _patch(path, 4 + 9 * 4, _i4(7804))
    with pytest.raises(scio.DumpError) as ei:
        scio.read_dump(path)
    assert _one_line_error(ei, path) == "header NLEFT=7804 outside 0..N=7803"


def test_foreign_files(tmp_path, tmp_copy):
    x = tmp_path / "x.sph"
    x.write_bytes(_i4(12) + b"hello world!" + _i4(12))
    with pytest.raises(scio.DumpError) as ei:
        scio.read_dump(x)
    assert _one_line_error(ei, x) == \
        "not a StarCrash dump (first record length 12, expected 148 or 256)"
    energy = tmp_copy("1es/energy.sph")
    with pytest.raises(scio.DumpError) as ei:
        scio.read_dump(energy)
    assert "not a StarCrash dump" in _one_line_error(ei, energy)
    empty = tmp_path / "empty.sph"
    empty.write_bytes(b"")
    with pytest.raises(scio.DumpError) as ei:
        scio.read_dump(empty)
    assert "not a StarCrash dump" in _one_line_error(ei, empty)
    missing = tmp_path / "missing.sph"
    with pytest.raises(scio.DumpError) as ei:
        scio.read_dump(missing)
    assert "cannot read" in _one_line_error(ei, missing)


def test_big_dump_is_fast(tmp_path):
    """N = 10^6 particles: write and read back in a few seconds (vectorised records)."""
    import time

    n = 1_000_000
    rng = np.random.default_rng(7)
    arrays = {f: rng.standard_normal(n).astype(np.float32).astype(np.float64)
              for f in scio.PARTICLE_FIELDS}
    d = scio.Dump(n=n, nleft=n, nnopt=48, **arrays)
    path = tmp_path / "big.sph"
    t0 = time.perf_counter()
    scio.write_dump(path, d)
    t1 = time.perf_counter()
    e = scio.read_dump(path)
    t2 = time.perf_counter()
    assert path.stat().st_size == 172 + 92 * n
    assert np.array_equal(e.rho, d.rho) and np.array_equal(e.uz, d.uz)
    assert t2 - t1 < 10.0 and t1 - t0 < 20.0


def test_iter_dumps(tmp_path):
    for name in ("out010.sph", "out000.sph", "out005.sph", "out1000.sph", "outabc.sph",
                 "restart.sph", "out002.txt"):
        (tmp_path / name).write_bytes(b"")
    (tmp_path / "out003.sph").mkdir()
    got = [p.name for p in scio.iter_dumps(tmp_path)]
    assert got == ["out000.sph", "out005.sph", "out010.sph", "out1000.sph"]


def test_iter_dumps_reference(reference_dir):
    got = [p.name for p in scio.iter_dumps(reference_dir / "hy1_ngr2")]
    assert got == ["out000.sph", "out006.sph", "out012.sph"]


# ------------------------------------------------------------------------------ Ew.d formatting


@pytest.mark.parametrize("value,width,digits,text", [
    (9.817242, 15, 7, "  0.9817242E+01"),
    (-0.754828, 15, 7, " -0.7548280E+00"),
    (0.0, 15, 7, "  0.0000000E+00"),
    (-0.0, 15, 7, " -0.0000000E+00"),
    (1000.0, 15, 7, "  0.1000000E+04"),
    (0.99999999, 15, 7, "  0.1000000E+01"),
    (1.5e-100, 15, 7, "  0.1500000E-99"),
    (-2.5e-101, 15, 7, " -0.2500000-100"),
    (3.0e200, 15, 7, "  0.3000000+201"),
    (2.05876, 14, 6, "  0.205876E+01"),
    (-0.5, 13, 7, "-.5000000E+00"),
    (0.5, 7, 3, "*******"),
    (float("nan"), 15, 7, "            NaN"),
    (float("inf"), 15, 7, "       Infinity"),
    (float("-inf"), 14, 6, "     -Infinity"),
    (float("-inf"), 7, 3, "   -Inf"),
])
def test_format_e_cases(value, width, digits, text):
    assert scio.format_e(value, width, digits) == text


def test_format_e_matches_gfortran(tmp_path):
    """Compare format_e with real gfortran output for float32 and float64 values."""
    gfortran = require_program("gfortran")
    rng = np.random.default_rng(3)
    v32 = (rng.standard_normal(3000) * 10.0 ** rng.integers(-44, 38, 3000)).astype(np.float32)
    v64 = rng.standard_normal(3000) * 10.0 ** rng.integers(-300, 300, 3000)
    v64 = np.concatenate([v64, [0.0, -0.0, 5e-324, 1.7e308, 0.12345675, 0.99999995,
                                9.99999995e99, np.nan, np.inf, -np.inf]])
    v32.tofile(tmp_path / "a.bin")
    v64.tofile(tmp_path / "b.bin")
    fmt = "(E15.7,E14.6,E13.7,E9.2)"
    src = f"""program fe
  implicit none
  real(4) :: a({v32.size})
  real(8) :: b({v64.size})
  integer :: i, u
  open(newunit=u, file='a.bin', access='stream', form='unformatted'); read(u) a; close(u)
  open(newunit=u, file='b.bin', access='stream', form='unformatted'); read(u) b; close(u)
  open(newunit=u, file='out.txt')
  do i = 1, size(a)
    write(u, '{fmt}') a(i), a(i), a(i), a(i)
  end do
  do i = 1, size(b)
    write(u, '{fmt}') b(i), b(i), b(i), b(i)
  end do
  close(u)
end program fe
"""
    (tmp_path / "fe.f90").write_text(src)
    subprocess.run([gfortran, "fe.f90", "-o", "fe"], cwd=tmp_path, check=True)
    subprocess.run(["./fe"], cwd=tmp_path, check=True)
    lines = (tmp_path / "out.txt").read_text().splitlines()
    values = [float(v) for v in v32] + [float(v) for v in v64]
    assert len(lines) == len(values)
    specs = ((15, 7), (14, 6), (13, 7), (9, 2))
    bad = [(v, ln) for v, ln in zip(values, lines, strict=True)
           if "".join(scio.format_e(v, w, d) for w, d in specs) != ln]
    assert bad == []


# ------------------------------------------------------------------------------ history files


def test_energy_1es(reference_dir):
    e = scio.read_energy(reference_dir / "1es" / "energy.sph")
    assert len(e) == 185
    assert e.dtype.names == scio.ENERGY_COLUMNS
    assert e.epot[-1] == -0.7548174
    assert e["t"][-1] == 10.0
    assert e.eint[-1] == 0.2500847 and e.etot[-1] == -0.5047282
    assert np.all(np.diff(e.t) > 0)


def test_history_reformat_identical(reference_dir):
    """Every line of every reference history file: parse, then format, gives the same line."""
    checked = 0
    for folder, name, reader, columns, width, digits in _existing_history(reference_dir):
        path = reference_dir / folder / name
        h = reader(path)
        lines = path.read_text().splitlines()
        assert len(h) == len(lines) > 0, path
        assert h.dtype.names == columns
        for row, line in zip(h, lines, strict=True):
            assert scio.format_history_line(row, width, digits) == line, (path, line)
        checked += 1
    assert checked >= 19


def test_history_writers_reproduce_files(reference_dir, tmp_path):
    writers = {"energy.sph": scio.write_energy, "com.sph": scio.write_com,
               "spin.sph": scio.write_spin, "biout.sph": scio.write_biout,
               "gwdata.sph": scio.write_gwdata}
    for name, writer in writers.items():
        src = reference_dir / "2cs" / name
        h = getattr(scio, "read_" + name[:-4])(src)
        out = tmp_path / name
        writer(out, h)
        assert out.read_bytes() == src.read_bytes(), name
        # plain 2-D arrays work too
        writer(out, np.column_stack([h[c] for c in h.dtype.names]))
        assert out.read_bytes() == src.read_bytes(), name


def test_history_empty_and_blank(tmp_path):
    p = tmp_path / "energy.sph"
    p.write_text("")
    e = scio.read_energy(p)
    assert len(e) == 0 and e.dtype.names == scio.ENERGY_COLUMNS and e.t.shape == (0,)
    p.write_text("\n\n")
    assert len(scio.read_energy(p)) == 0


def test_history_fused_nan_inf_and_exponents(tmp_path):
    p = tmp_path / "h.sph"
    # Width-13 fields that touch each other; NaN / Infinity; 3-digit exponent without 'E'.
    line = "-.5000000E+00" + "-.1234567E-01" + "          NaN" + "     Infinity" \
        + " 0.1234567-99" + "0.1234567+100"
    p.write_text(line + "\n" + line + "\n")
    h = scio.read_history(p, ("a", "b", "c", "d", "e", "f"), width=13)
    assert len(h) == 2
    assert h.a[0] == -0.5 and h.b[1] == -0.01234567
    assert np.isnan(h.c[0]) and h.d[0] == np.inf
    assert h.e[0] == 0.1234567e-99 and h.f[0] == 0.1234567e100
    # A line that does not have the fixed width falls back to whitespace splitting.
    p.write_text("1.0 2.0 3.0 4.0 5.0 6.0 7.0\n")
    g = scio.read_biout(p)
    assert list(g[0]) == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]
    p.write_text("  0.1000000D+01 -Infinity\n")
    assert list(scio.read_history(p, ("a", "b"))[0]) == [1.0, -np.inf]


def test_history_errors(tmp_path):
    p = tmp_path / "energy.sph"
    good = scio.format_history_line([1.0] * 8)
    p.write_text(good + "\n" + good[:-15] + "\n")
    with pytest.raises(scio.HistoryError) as ei:
        scio.read_energy(p)
    assert str(ei.value) == f"{p}: line 2: found 7 values, expected 8"
    p.write_text(good + "\n" + good[:-15] + "  0.12abc67E+01" + "\n")
    with pytest.raises(scio.HistoryError) as ei:
        scio.read_energy(p)
    assert str(ei.value) == f"{p}: line 2, column 8: cannot read '0.12abc67E+01' as a number"
    with pytest.raises(scio.HistoryError, match="cannot read"):
        scio.read_energy(tmp_path / "none.sph")


# ------------------------------------------------------------------------------ pos.sph


@pytest.mark.parametrize("folder", ["1es", "2cr", "hy1_ngr2"])
def test_reference_pos(reference_dir, folder):
    p = scio.read_pos(reference_dir / folder / "pos.sph")
    assert (p.n, p.nnopt) == (7803, 48)
    assert (p.hmin, p.hmax, p.gam) == (-1.0, 1.0, 2.0)
    assert p.trelax == 1.5  # really YGRLIM: the b2pos header bug (spec §11 B24)
    assert p.x.shape == (7803,) and abs(p.total_mass - 1.0) < 1e-5
    assert np.all(p.hp > 0) and np.all(p.rho > 0)
    assert p.pos.shape == (7803, 3)


def test_dump_to_pos_reproduces_b2pos(reference_dir, tmp_path):
    """b2pos made 1es/pos.sph from 1es/out010.sph; ours gives the same lines (header fixed)."""
    d = scio.read_dump(reference_dir / "1es" / "out010.sph")
    pos = scio.dump_to_pos(d)
    assert pos.trelax == d.trelax == 1.0
    ref = scio.read_pos(reference_dir / "1es" / "pos.sph")
    for f in scio.POS_FIELDS:
        # pos.sph holds 7 significant digits of the float32 dump values
        assert np.allclose(getattr(pos, f), getattr(ref, f), rtol=5e-7 * 10, atol=0), f
    out = tmp_path / "pos.sph"
    scio.write_pos(out, pos)
    mine = out.read_text().splitlines()
    theirs = (reference_dir / "1es" / "pos.sph").read_text().splitlines()
    assert mine[1:] == theirs[1:]
    assert mine[0][:-15] == theirs[0][:-15]
    assert mine[0][-15:] == "  0.1000000E+01" and theirs[0][-15:] == "  0.1500000E+01"
    again = scio.read_pos(out)
    assert again.n == pos.n and np.array_equal(again.rho, ref.rho)


def test_pos_errors(tmp_path, tmp_copy):
    path = tmp_copy("1es/pos.sph")
    lines = path.read_text().splitlines()
    path.write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(scio.PosError) as ei:
        scio.read_pos(path)
    assert str(ei.value) == f"{path}: header N=7803 but 7802 particle lines follow"
    path.write_text("\n".join(lines + lines[-1:]) + "\n")
    with pytest.raises(scio.PosError, match="7804 particle lines"):
        scio.read_pos(path)
    path.write_text("  7803    48 -0.1000000E+01\n")
    with pytest.raises(scio.PosError, match=r"line 1: found 3 header values"):
        scio.read_pos(path)
    path.write_text("")
    with pytest.raises(scio.PosError, match="empty file"):
        scio.read_pos(path)
    bad = lines[:3]
    bad[2] = bad[2][:30] + "  0.12x4567E+01" + bad[2][45:]
    path.write_text("\n".join(bad).replace("  7803", "     2", 1) + "\n")
    with pytest.raises(scio.PosError) as ei:
        scio.read_pos(path)
    assert str(ei.value).startswith(f"{path}: line 3, column 3: cannot read")
    p = scio.read_pos(tmp_copy("2cr/pos.sph", dest="pos2.sph"))
    p.n = 10 ** 7
    with pytest.raises(ValueError, match="I6"):
        scio.write_pos(tmp_path / "x.sph", p)


def test_pos_whitespace_header(tmp_path):
    path = tmp_path / "pos.sph"
    path.write_text("2 48 -1.0 1.0 2.0 1.0\n"
                    "1 2 3 0.5 0.1 1.0 0.6\n"
                    "-1 -2 -3 0.5 0.1 1.0 0.6\n")
    p = scio.read_pos(path)
    assert (p.n, p.nnopt, p.trelax) == (2, 48, 1.0)
    assert list(p.z) == [3.0, -3.0] and p.total_mass == 1.0


# Validation V116 (README)
def test_read_restart_aux(tmp_path: Path) -> None:
    """io.read_restart_aux on restart.aux files built from the layout of fortran/dump_io.f90:
    SCAUX001 (UIJMAX, DIVV), SCAUX002 with FLAGS 3 (ALPHA_i and HPREV) and FLAGS 7 (and the memory
    order) give the arrays back exactly; another magic, a truncated file and a wrong length are
    refused naming the file."""
    n = 5
    rng = np.random.default_rng(3)
    arrays = rng.normal(size=(4, n))
    head1 = b"SCAUX001" + np.array([n, 7], "=i8").tobytes() + np.array([1.25], "=f8").tobytes()
    (tmp_path / "a1").write_bytes(head1 + arrays[:2].tobytes())
    aux = scio.read_restart_aux(tmp_path / "a1")
    assert (aux.n, aux.nit, aux.t, aux.dt, aux.alpha, aux.hprev) == (n, 7, 1.25, None, None, None)
    np.testing.assert_array_equal(aux.divv, arrays[1])
    head2 = (b"SCAUX002" + np.array([n, 9], "=i8").tobytes() + np.array([2.5, 0.01], "=f8")
             .tobytes() + np.array([3], "=i8").tobytes())
    (tmp_path / "a2").write_bytes(head2 + arrays.tobytes())
    aux = scio.read_restart_aux(tmp_path / "a2")
    assert (aux.nit, aux.t, aux.dt) == (9, 2.5, 0.01)
    np.testing.assert_array_equal(aux.alpha, arrays[2])
    np.testing.assert_array_equal(aux.hprev, arrays[3])
    assert aux.order is None
    # FLAGS 7: the memory order (PARTICLEORDER = 1) follows as N int64
    order = np.array([3, 1, 5, 2, 4], "=i8")
    head7 = head2[:40] + np.array([7], "=i8").tobytes()
    (tmp_path / "a7").write_bytes(head7 + arrays.tobytes() + order.tobytes())
    aux = scio.read_restart_aux(tmp_path / "a7")
    np.testing.assert_array_equal(aux.hprev, arrays[3])
    np.testing.assert_array_equal(aux.order, order)
    for name, data in (("bad", b"SCAUX003" + head2[8:]), ("short", head2[:20]),
                       ("long", head2 + arrays.tobytes() + b"x")):
        (tmp_path / name).write_bytes(data)
        with pytest.raises(scio.DumpError, match=name):
            scio.read_restart_aux(tmp_path / name)
