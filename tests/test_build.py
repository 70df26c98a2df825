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
