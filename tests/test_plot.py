"""`starcrash plot` and the diagnostics behind it: PNGs of the expected size, the SPH map of a
relaxed star circularly symmetric, Lane-Emden profiles, DENSPLOT grids."""

from __future__ import annotations

import math
import shutil
import struct
from pathlib import Path

import numpy as np
import pytest

from conftest import reference_file, require_module
from corehelp import run_cli
from starcrash import analysis, plot
from starcrash import io as scio


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", path
    return struct.unpack(">II", data[16:24])


def _not_blank(path: Path) -> None:
    from matplotlib.image import imread

    img = imread(path)
    assert img.std() > 0.05, path        # an image with content, not one colour
    assert path.stat().st_size > 20_000, path


def _write_densplot(path: Path, grid: np.ndarray) -> None:
    body = np.ascontiguousarray(grid, dtype="<i4").tobytes()
    marker = struct.pack("<i", len(body))
    path.write_bytes(marker + body + marker)


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory) -> Path:
    """The reference 1es run (energy.sph, out000/005/010.sph) plus a binary history and a
    DENSPLOT grid of its last dump."""
    d = tmp_path_factory.mktemp("run")
    for name in ("sph.input", "sph.init", "energy.sph", "out000.sph", "out005.sph",
                 "out010.sph"):
        shutil.copyfile(reference_file("1es", name), d / name)
    t = np.linspace(0.0, 4.0, 41)
    scio.write_biout(d / "biout.sph", np.column_stack(
        [t, 3.0 - 0.1 * t, 0.8 * t, np.ones_like(t), np.ones_like(t), 0 * t, 0 * t]))
    dump = scio.read_dump(d / "out010.sph")
    _, grid = analysis.densplot_grid(dump.pos, dump.am, dump.hp)
    _write_densplot(d / "dens0185.dat", grid)
    return d


def test_plot_directory_cli(run_folder: Path, tmp_path: Path) -> None:
    out = tmp_path / "png"
    proc = run_cli(["plot", str(run_folder), "-o", str(out), "--npix", "128"])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    expect = {"energy.png": "energy", "density_map_010.png": "density_map",
              "profile_010.png": "profile", "separation.png": "separation",
              "densplot_0185.png": "densplot"}
    assert sorted(p.name for p in out.iterdir()) == sorted(expect)
    for name, kind in expect.items():
        assert _png_size(out / name) == plot.FIGURE_PIXELS[kind], name
        _not_blank(out / name)
        assert f"wrote {out / name}" in proc.stdout


def test_plot_all_dumps(run_folder: Path, tmp_path: Path) -> None:
    written, _ = plot.plot_directory(run_folder, out_dir=tmp_path, all_files=True, npix=64)
    names = {p.name for p in written}
    assert {"density_map_000.png", "density_map_005.png", "density_map_010.png"} <= names


def test_plot_failures(tmp_path: Path) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    proc = run_cli(["plot", str(empty)])
    assert proc.returncode == 2 and "nothing to plot" in proc.stderr
    proc = run_cli(["plot", str(tmp_path / "missing")])
    assert proc.returncode == 2 and "not a directory" in proc.stderr
    (empty / "energy.sph").write_text("")
    proc = run_cli(["plot", str(empty)])
    assert proc.returncode == 2 and "nothing to plot" in proc.stderr
    binary = scio.read_dump(reference_file("1es", "out010.sph"))
    binary.nleft = binary.n // 2
    with pytest.raises(plot.PlotError, match="binary"):
        plot.plot_profile(binary, tmp_path / "p.png")


# ---------------------------------------------------------------------------------------------
# The maps and profiles themselves
# ---------------------------------------------------------------------------------------------

#: Tolerance of the circular-symmetry check: the sector means of every ring inside 0.9 R agree
#: to 2% (the relaxed reference star reaches 0.5%; a 10% stretch along x gives > 5%).
SYMMETRY_TOL = 0.02


# Validation V49 (README)
def test_relaxed_star_map_is_circularly_symmetric() -> None:
    d = scio.read_dump(reference_file("1es", "out010.sph"))
    for kind in ("column", "slice"):
        m = analysis.sph_map(d.pos, d.am, d.hp, kind=kind, npix=128, half_width=1.2)
        _, scatter = analysis.ring_asymmetry(m, rmax=0.9, nrings=9, nsectors=12)
        assert np.all(np.isfinite(scatter))
        assert scatter.max() < SYMMETRY_TOL, (kind, scatter)
    # the same check fails for a star stretched by 10% along x
    stretched = d.pos * np.array([1.1, 1.0, 1.0])
    m = analysis.sph_map(stretched, d.am, d.hp, kind="column", npix=128, half_width=1.2)
    _, scatter = analysis.ring_asymmetry(m, rmax=0.9, nrings=9)
    assert scatter.max() > 2.5 * SYMMETRY_TOL


def test_column_map_conserves_mass() -> None:
    d = scio.read_dump(reference_file("1es", "out010.sph"))
    m = analysis.sph_map(d.pos, d.am, d.hp, kind="column", npix=128, half_width=1.3)
    dx = (m.extent[1] - m.extent[0]) / 128
    assert m.values.sum() * dx * dx == pytest.approx(d.total_mass, rel=2e-3)
    q = np.linspace(0.0, 2.0, 4001)
    assert np.trapezoid(analysis.column_kernel(q) * 2 * np.pi * q, q) == pytest.approx(1, abs=1e-4)


def test_lane_emden() -> None:
    le = analysis.lane_emden(1.0)
    assert le.xi1 == pytest.approx(math.pi, rel=1e-9)
    assert le.dtheta1 == pytest.approx(-1 / math.pi, rel=1e-9)
    assert le.central_density(1, 1) == pytest.approx(math.pi / 4, rel=1e-9)
    assert le.polytropic_constant(1, 1) == pytest.approx(2 / math.pi, rel=1e-9)
    assert analysis.lane_emden(0.0).xi1 == pytest.approx(math.sqrt(6), rel=1e-9)
    assert analysis.lane_emden(1.5).xi1 == pytest.approx(3.65375, abs=1e-5)
    assert analysis.lane_emden(3.0).xi1 == pytest.approx(6.89685, abs=1e-5)
    with pytest.raises(ValueError):
        analysis.lane_emden(5.0)
    r = np.linspace(0.01, 0.99, 50)
    np.testing.assert_allclose(analysis.polytrope_density(r, 2.0),
                               0.25 * np.sin(np.pi * r) / r, rtol=1e-6)


def test_lane_emden_against_core_poly() -> None:
    _core = require_module("starcrash._core")
    for n in (1.0, 1.5, 3.0):
        rho, k, ierr, _ = _core.sc_poly(n, 1.0, 1.0, 10000)
        assert ierr == 0
        le = analysis.lane_emden(n)
        # POLY stops at the grid point just past the zero (spec §9.1): agreement to 1e-3
        assert le.central_density(1, 1) == pytest.approx(rho[0], rel=1e-3)
        assert le.polytropic_constant(1, 1) == pytest.approx(k, rel=1e-3)


def test_relaxed_profile_follows_lane_emden() -> None:
    d = scio.read_dump(reference_file("1es", "out010.sph"))
    prof = analysis.radial_profile(d.pos, d.am, d.rho, nbins=16, rmax=0.8)
    le = analysis.polytrope_density(prof.r, d.gam, d.total_mass, 1.0)
    rel = np.abs(prof.rho_mean - le) / le
    assert rel.max() < 0.03, rel
    assert prof.count.sum() == np.count_nonzero(prof.r_particles <= 0.8)


def test_densplot_reader(tmp_path: Path) -> None:
    g = np.arange(96 * 96 * 48, dtype=np.int32).reshape(48, 96, 96) % 255
    _write_densplot(tmp_path / "dens0001.dat", g)
    np.testing.assert_array_equal(analysis.read_densplot(tmp_path / "dens0001.dat"), g)
    (tmp_path / "bad.dat").write_bytes(b"\x00" * 100)
    with pytest.raises(ValueError, match="bad.dat"):
        analysis.read_densplot(tmp_path / "bad.dat")
    x, y, z = analysis.densplot_coordinates()
    assert x[0] == pytest.approx(-4 + 1 / 12) and x[-1] == pytest.approx(4.0)
    assert z[-1] == pytest.approx(2.0) and len(z) == 48
