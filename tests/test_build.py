"""The flags the core was compiled with (sc_build_info: Fortran 2008 compiler_options).

The core's results must not depend on how it was built (meson option cpu: x86-64-v2 by
default, native or x86-64-v3 for speed): no fused multiply-add contraction and no
-ffast-math, which would change the round-off and break bit-exact restarts between builds.
"""

from starcrash import _core


def test_core_flags_keep_results_independent_of_the_isa() -> None:
    version, options = (v.decode().strip() for v in _core.sc_build_info())
    flags = options.split()
    assert version, "compiler_version() is empty"
    assert "-ffp-contract=off" in flags
    assert not any(f in flags for f in ("-ffast-math", "-Ofast", "-funsafe-math-optimizations"))
    assert any(f.startswith("-O") for f in flags)
    assert sum(f.startswith("-march=") for f in flags) <= 1


def test_every_fortran_include_is_a_build_dependency_of_the_core() -> None:
    """Issue 17 (6): an edit to an INCLUDEd file must rebuild the core.

    Meson does not follow Fortran INCLUDE lines, so meson.build lists them in
    ``fortran_includes`` (their hashes key the core's compile flags). This fails when a
    source includes a local file that the list lacks, or the list names a missing file. The
    includes generated from python/starcrash/variables.py (issue 19) are keyed by that file's
    hash (``generated_include_sources``); any other include must be fftw3.f03.
    """
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    meson = (root / "meson.build").read_text()
    target = re.search(r"custom_target\(\s*'input_table',(.*?)\n\)", meson, flags=re.S)
    assert target, "meson.build has no input_table target"
    generated = set(re.findall(r"'([a-z_]+\.inc)'", target.group(1)))
    included = set()
    for src in (root / "fortran").glob("*.f90"):
        for name in re.findall(r"^\s*include\s+'([^']+)'", src.read_text(), flags=re.M | re.I):
            if (root / "fortran" / name).exists():
                included.add(f"fortran/{name}")
            else:  # a system header, or made at build time from a table keyed in the flags
                assert name == "fftw3.f03" or name in generated, name
    listed = re.search(r"fortran_includes\s*=\s*\[([^\]]*)\]", meson)
    assert listed, "meson.build has no fortran_includes list"
    names = set(re.findall(r"'([^']+)'", listed.group(1)))
    assert included, "no local Fortran include found (the scan is broken)"
    assert included <= names, f"includes missing from meson.build: {sorted(included - names)}"
    assert all((root / n).exists() for n in names), names
    # the generated includes are keyed by the hash of the file they are made from
    sources = re.search(r"generated_include_sources\s*=\s*\[([^\]]*)\]", meson)
    assert sources and "'python/starcrash/variables.py'" in sources.group(1)
    assert "input: 'python/starcrash/variables.py'" in target.group(1)
