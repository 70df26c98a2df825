# starcrash: one static library of Fortran objects (the SPH core), linked into
#   - the f2py extension module starcrash._core (Python package in python/starcrash)
#   - the MPI executable starcrash.x (installed to bindir = the venv's bin/)
# Built by meson-python from `pip install .` (see pyproject.toml, scripts/install.sh).
project(
  'starcrash',
  ['c', 'fortran'],
  version: '0.1.0',
  meson_version: '>= 1.1.0',
  default_options: [
    'buildtype=release',      # -O3, no debug info
    'b_ndebug=if-release',
    'b_staticpic=true',       # the static core goes into a shared Python module
    'warning_level=1',
    'fortran_std=none',
  ],
)

fc = meson.get_compiler('fortran')
cc = meson.get_compiler('c')

# ---------------------------------------------------------------------------
# Compiler flags.
# -O3 comes from buildtype=release.  -funroll-loops helps the kernel/neighbour
# loops.  The ISA is the option `cpu` (meson.options): by default x86-64-v2
# (SSE4.2, POPCNT: every x86-64 CPU since ~2009), not -march=native, so a built
# wheel stays valid on any machine it is copied to; `-Dcpu=native` builds for the
# CPU at hand (AVX2 on most machines: 4-6% faster per iteration, benchmarks/README.md).
# -ffp-contract=off: no fused multiply-add, so that every -march gives the same bits
# (x86-64-v2 has no FMA; on v3 gcc would otherwise fuse a*b+c and change round-off).
# No -ffast-math: the core must be reproducible to round-off between rank counts
# and across restarts (spec §11).
# -fno-semantic-interposition: calls inside the -fPIC core may be inlined (nobody
# interposes them).  -fno-trapping-math: the compiler may compute both sides of a
# select (the kernel's two pieces) and vectorise; values are unchanged (only the
# assumption that floating-point operations never trap), unlike -ffast-math.
opt_args = ['-funroll-loops', '-fno-semantic-interposition', '-fno-trapping-math',
            '-ffp-contract=off']
if host_machine.cpu_family() == 'x86_64'
  march = '-march=' + get_option('cpu')
  if not fc.has_argument(march)
    error('option cpu: ' + fc.get_id() + ' does not accept ' + march)
  endif
  opt_args += [march]
endif
fortran_opt = fc.get_supported_arguments(opt_args)
c_opt = cc.get_supported_arguments(opt_args)
# Our own Fortran only: strict typing, no line-length limit.  (Not applied to the
# f2py-generated fixed-form wrappers.)
fortran_strict = fc.get_supported_arguments(['-fimplicit-none', '-ffree-line-length-none'])
add_project_arguments(fortran_opt, language: 'fortran')
add_project_arguments(c_opt, language: 'c')

# ---------------------------------------------------------------------------
# External libraries.
mpi_dep = dependency('mpi', language: 'fortran')
fftw_dep = dependency('fftw3')                    # pkg-config fftw3.pc
# Serial FFTW only: the gravity FFT (fortran/gravity_fft.f90) makes its own slab
# decomposition and MPI_Alltoallw exchanges, so FFTW's MPI library is not needed.
# gfortran does not search /usr/include for INCLUDE lines, so the directory of
# fftw3.f03 (FFTW's includedir) is passed explicitly to the Fortran compiles.
fs = import('fs')
fftw_incdir = fftw_dep.get_variable(pkgconfig: 'includedir', default_value: '/usr/include')
if not fs.exists(fftw_incdir / 'fftw3.f03')
  error('fftw3.f03 not found in ' + fftw_incdir + ' (install libfftw3-dev)')
endif
fftw_fortran_inc = declare_dependency(include_directories: include_directories(fftw_incdir))
core_deps = [mpi_dep, fftw_dep, fftw_fortran_inc]
# OpenMP threads inside a rank (fortran/threads.f90): the option `openmp` (meson.options);
# results are the same bits with any thread count, and a build without it runs 1 thread.
omp_dep = dependency('openmp', language: 'fortran', required: get_option('openmp'))
if omp_dep.found()
  core_deps += [omp_dep]
endif

py = import('python').find_installation(pure: false)
py_dep = py.dependency()

# numpy and f2py C headers of the Python that builds us (build isolation or the
# venv).  Meson refuses absolute include paths inside the source tree, which is
# where they are when the venv is <repo>/.venv: give those relative to it.
np_paths_py = '''
import os, sys
import numpy, numpy.f2py
root = os.path.realpath(sys.argv[1])
for path in (numpy.get_include(), numpy.f2py.get_include()):
    path = os.path.realpath(path)
    inside = os.path.commonpath([root, path]) == root
    print(os.path.relpath(path, root) if inside else path)
'''
np_paths = run_command(py, ['-c', np_paths_py, meson.project_source_root()],
  check: true).stdout().strip().split('\n')
incdir_numpy = np_paths[0]
incdir_f2py = np_paths[1]
np_inc = include_directories(incdir_numpy, incdir_f2py)
fortranobject_c = files(incdir_f2py / 'fortranobject.c')

# ---------------------------------------------------------------------------
# The Fortran core (meson scans `use` statements for the compile order).
core_sources = files(
  'fortran/kinds.f90',
  'fortran/timing.f90',
  'fortran/text_case.f90',
  'fortran/params.f90',
  'fortran/state.f90',
  'fortran/parallel.f90',
  'fortran/threads.f90',
  'fortran/kernel.f90',
  'fortran/neighbours.f90',
  'fortran/buffers.f90',
  'fortran/eos.f90',
  'fortran/gradh.f90',
  'fortran/particle_order.f90',
  'fortran/density.f90',
  'fortran/viscosity.f90',
  'fortran/forces.f90',
  'fortran/gravity_fft.f90',
  'fortran/gravity_short.f90',
  'fortran/radiation_reaction.f90',
  'fortran/relaxation.f90',
  'fortran/integrator.f90',
  'fortran/polytrope.f90',
  'fortran/random.f90',
  'fortran/setups_single.f90',
  'fortran/setups_binary.f90',
  'fortran/point_masses.f90',
  'fortran/mesa_profile.f90',
  'fortran/setups_profile.f90',
  'fortran/history_row.f90',
  'fortran/biout.f90',
  'fortran/gwout.f90',
  'fortran/setups.f90',
  'fortran/sha256.c',
  'fortran/posix.f90',
  'fortran/checksum.f90',
  'fortran/dump_io.f90',
  'fortran/densplot.f90',
  'fortran/history_io.f90',
  'fortran/driver.f90',
)

# Fortran INCLUDE files.  Meson's Fortran scanner follows `use` but not `include`,
# and it does not ask gfortran for dependency files (gfortran -MD needs -cpp), so
# ninja would not know that an object includes one of these: an edit would leave
# the installed core with the old code.  Each include's hash goes into the core's
# compile flags as an inert -D (gfortran ignores it without -cpp): fs.read makes
# meson reconfigure when the file changes, the flags change, and ninja recompiles
# every object of the core.
# The generated includes of module params (below) are keyed the same way, by the hash of
# the table they are made from: an edit of the table reconfigures and recompiles the core.
fortran_includes = ['fortran/kernel_spline.inc', 'fortran/kernel_wendland.inc',
                    'fortran/kernel_blocks.inc', 'fortran/av_pair.inc']
generated_include_sources = ['python/starcrash/variables.py']
include_stamps = []
foreach inc : fortran_includes + generated_include_sources
  # fs.read registers the file as a reconfigure dependency; the hash keys the flags
  fs.read(inc)
  include_stamps += '-DSTARCRASH_INCLUDE_' + fs.stem(inc).to_upper() + '=' + fs.hash(inc, 'md5')
endforeach

# The one table of the &INPUT / &INITT variables (python/starcrash/variables.py, also the
# Python package's) written as the Fortran includes of module params (fortran/params.f90):
# declarations and defaults, the namelist group, the name/type/rule arrays, an accessor.
# Build outputs only (never committed). As a source of the core they are made before any
# compile (an order-only dependency); the hash above makes an edit of the table recompile.
input_table = custom_target(
  'input_table',
  input: 'python/starcrash/variables.py',
  output: ['input_table.inc', 'input_namelist.inc', 'input_procs.inc'],
  command: [py, '@INPUT@', '@OUTDIR@'],
)

core_lib = static_library(
  'starcrash_core',
  core_sources + [input_table],
  extra_files: fortran_includes,
  fortran_args: fortran_strict + include_stamps,
  dependencies: core_deps,
  pic: true,
  install: false,
)

# ---------------------------------------------------------------------------
# The f2py surface: all api*.f90 go through f2py together -> one module `_core`.
api_sources = files(
  'fortran/api.f90',
  'fortran/api_gravity.f90',
  'fortran/api_setups.f90',
  'fortran/api_io.f90',
)

# The api files themselves are compiled with our strict flags into their own
# static library; the extension adds only the generated C and wrappers.
api_lib = static_library(
  'starcrash_api',
  api_sources,
  fortran_args: fortran_strict,
  link_with: core_lib,
  dependencies: core_deps,
  pic: true,
  install: false,
)

# f2py runner.  It writes the kind map (without one f2py silently maps real(dp)
# to C float), gives f2py ASCII copies of the api files (without
# charset_normalizer f2py reads sources as ASCII and dies on a '§' in a
# comment), runs f2py, fails the build if f2py still guessed a C type for
# some kind, and makes sure both wrapper files exist (f2py writes the F90 one
# only when module procedures are wrapped) so that the list of outputs is
# fixed.  f2py writes Fortran wrappers for functions (not for subroutines) that
# declare real(kind=dp) without importing dp, so `use kinds` is added to each.
# No backslashes in this string: meson turns them into slashes.
f2py_runner = '''
import pathlib, subprocess, sys
out = pathlib.Path(sys.argv[1])
cmap = out / "starcrash.f2cmap"
cmap.write_text("dict(real=dict(dp='double', sp='float'), "
                "integer=dict(i4='int', i8='long_long'), "
                "complex=dict(dp='complex_double', sp='complex_float'))")
srcdir = out / "f2py_sources"
srcdir.mkdir(exist_ok=True)
sources = []
for src in map(pathlib.Path, sys.argv[2:]):
    dst = srcdir / src.name
    text = src.read_bytes().decode("utf-8", errors="replace")
    dst.write_text(text.encode("ascii", errors="replace").decode("ascii"))
    sources.append(str(dst))
cmd = [sys.executable, "-m", "numpy.f2py", *sources, "-m", "_core", "--lower",
       "--f2cmap", str(cmap), "--build-dir", str(out)]
res = subprocess.run(cmd, capture_output=True, text=True)
log = res.stdout + res.stderr
(out / "f2py.log").write_text(log)
guessed = [line for line in log.splitlines() if line.startswith("getctype:")]
if res.returncode != 0 or guessed:
    sys.stderr.write(log if res.returncode != 0 else "f2py guessed C types:" + chr(10) + chr(10).join(guessed) + chr(10))
    sys.exit(res.returncode or 1)
for name in ("_core-f2pywrappers.f", "_core-f2pywrappers2.f90"):
    path = out / name
    lines = path.read_text().splitlines(True) if path.exists() else []
    fixed = []
    for line in lines:
        fixed.append(line)
        if line.lstrip().lower().startswith("subroutine f2pywrap"):
            fixed.append("      use kinds, only: dp, sp, i4, i8" + chr(10))
    path.write_text("".join(fixed))
'''

core_f2py = custom_target(
  'core_f2py',
  input: api_sources,
  output: ['_coremodule.c', '_core-f2pywrappers.f', '_core-f2pywrappers2.f90'],
  command: [py, '-c', f2py_runner, '@OUTDIR@', '@INPUT@'],
)

py.extension_module(
  '_core',
  [core_f2py, fortranobject_c],
  include_directories: np_inc,
  link_with: [api_lib, core_lib],
  dependencies: [py_dep] + core_deps,
  install: true,
  subdir: 'starcrash',
)

# ---------------------------------------------------------------------------
# The MPI executable, installed to bindir (meson-python: the wheel's scripts,
# i.e. <venv>/bin/starcrash.x).
executable(
  'starcrash.x',
  'fortran/starcrash_main.f90',
  'fortran/input_reader.f90',
  'fortran/signals.f90',
  'fortran/run_lock.c',
  'fortran/run_lock.f90',
  fortran_args: fortran_strict + include_stamps,
  link_with: core_lib,
  dependencies: core_deps,
  install: true,
)

# ---------------------------------------------------------------------------
# Pure-Python package.
install_subdir(
  'python/starcrash',
  install_dir: py.get_install_dir(),
  exclude_directories: ['__pycache__'],
)
