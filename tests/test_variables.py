"""The one table of the input variables (starcrash.variables) and what is made from it.

Python's reader (starcrash.inputs) and starcrash.x's (fortran/params.f90 + input_reader.f90,
through the includes meson generates from the table) take the variables, types, defaults and
single-variable rules from it; the rules across variables are the named CROSS_RULES, code on
both sides: the two implementations must name the same rules, and each rule has a case of the
bad-input corpus that both entry points refuse with the same line (tests/test_bad_inputs.py).
"""

from __future__ import annotations

import re
from dataclasses import MISSING, fields
from pathlib import Path

import numpy as np
import pytest

from starcrash import inputs, variables

REPO = Path(__file__).resolve().parents[1]
CORPUS = REPO / "tests" / "bad_inputs"

#: For every cross rule, the corpus cases that break it.
RULE_CASES: dict[str, list[str]] = {
    "nnopt_below_nnmax": ["input_nnopt_equals_nnmax", "input_nnopt_above_nnmax"],
    "grid_box_ordered": ["input_box_x_inverted", "input_box_z_empty"],
    "grid_limits_positive": ["input_ngr21_no_limit"],
    "hmax_not_below_hmin": ["input_hmax_below_hmin"],
    "trelax_when_relaxing": ["input_trelax_zero"],
    "nnopt_above_self_count": ["input_gradh_nnopt_20_c4", "input_gradh_nnopt_28_c6",
                               "input_gradh_nnopt_10_spline"],
    "nintvar_needs_gradh": ["input_nintvar_without_gradh"],
    "neos_needs_nintvar": ["input_neos_without_nintvar"],
    "hco_with_mco": ["input_mco_without_hco"],
    "mco_needs_gradh": ["input_mco_without_gradh"],
    "encounter_orbit": ["setup_hy1_vpeak_with_e0"],
    "memory": ["input_memory_particles", "input_memory_gravity_grid"],
    "nnopt_below_restart_n": ["dump_nnopt_above_n"],
}


def test_every_cross_rule_is_implemented_by_both_readers() -> None:
    """inputs._CROSS_CHECKS and params.cross_check name exactly the CROSS_RULES."""
    names = set(variables.CROSS_RULES)
    in_drivers = {"nnopt_below_restart_n"}  # checked once the dump is read (both drivers)
    assert not set(inputs._CROSS_CHECKS) & set(inputs._SETUP_CROSS_CHECKS)
    assert set(inputs._CROSS_CHECKS) | set(inputs._SETUP_CROSS_CHECKS) == names - in_drivers
    src = (REPO / "fortran" / "params.f90").read_text()
    body = src[src.index("subroutine cross_check("):src.index("end subroutine cross_check")]
    assert set(re.findall(r"case \('([a-z0-9_]+)'\)", body)) == names - in_drivers
    driver_py = (REPO / "python" / "starcrash" / "driver.py").read_text()
    dump_f90 = (REPO / "fortran" / "dump_io.f90").read_text()  # the dump read of driver_start
    assert "must be below the N=" in driver_py and "must be below the N=" in dump_f90


@pytest.mark.parametrize("rule", sorted(variables.CROSS_RULES))
def test_every_cross_rule_has_a_refused_case(rule: str) -> None:
    """Each cross rule is what refuses its corpus cases (both entry points: test_bad_inputs)."""
    assert set(RULE_CASES) == set(variables.CROSS_RULES)
    for case in RULE_CASES[rule]:
        expected = (CORPUS / case / "expected.txt").read_text().splitlines()[0]
        if rule == "nnopt_below_restart_n":  # the drivers' check, once the dump is read
            assert (CORPUS / case / "restart.sph").is_file()
            assert "must be below the N=" in expected
            continue
        run = inputs.read_input(CORPUS / case / "sph.input", check=False)
        if rule in inputs._SETUP_CROSS_CHECKS:  # a rule of the setup named in sph.init
            code = inputs.read_init(CORPUS / case / "sph.init", check_files=False)
            msg = inputs._SETUP_CROSS_CHECKS[rule](run, code)
        else:
            check = inputs._CROSS_CHECKS[rule]
            msg = check(run, False) or check(run, True)  # a restart's validation, a new run's
        assert msg is not None, case
        assert expected in f"sph.input: {msg}", (case, msg)


def test_check_order_names_only_checks_of_the_table() -> None:
    """CHECK_ORDER: variable rules, NAME@setup rules and cross rules, each at most once."""
    seq = variables.check_sequence()
    assert len(seq) == len(set(seq))
    for check in variables.CHECK_ORDER:
        if check in variables.CROSS_RULES:
            continue
        if check.endswith("@setup"):
            assert variables.by_name(check[:-6]).setup_rule, check
        else:
            assert variables.by_name(check).rule, check
    ruled = {v.name for v in variables.VARIABLES if v.rule and v.group == "input"}
    setup = {f"{v.name}@setup" for v in variables.VARIABLES if v.setup_rule}
    assert ruled | setup <= set(seq)
    assert set(seq) <= ruled | setup | set(variables.CROSS_RULES)


def test_unlisted_rules_run_after_the_listed_ones(monkeypatch: pytest.MonkeyPatch) -> None:
    """A variable whose rule CHECK_ORDER does not name is still checked (adding one is one edit)."""
    short = tuple(c for c in variables.CHECK_ORDER if c != "nitch")
    monkeypatch.setattr(variables, "CHECK_ORDER", short)
    assert variables.check_sequence()[-1] == "nitch"


def test_rules_parse() -> None:
    r = variables.parse_rule("> 4/3")
    assert (r.op, r.bound, r.text) == (">", 4.0 / 3.0, "4/3")
    assert variables.parse_rule("in 0,1,2,3").values == (0, 1, 2, 3)
    r = variables.parse_rule("in (0, 1]")
    assert (r.op, r.bound, r.upper) == ("interval", 0.0, 1.0)
    assert variables.parse_rule("even >= 8").op == "even>="
    with pytest.raises(ValueError):
        variables.parse_rule("< 3")
    for v in variables.VARIABLES:
        if v.group == "input":
            v.parsed, v.parsed_setup  # noqa: B018  (every rule of the table parses)


def test_runinput_is_the_table() -> None:
    """RunInput's fields are the &INPUT rows: names in namelist order, types and defaults."""
    rows = [v for v in variables.VARIABLES if v.group == "input"]
    fs = fields(inputs.RunInput)
    assert [f.name for f in fs] == [v.name for v in rows]
    for f, v in zip(fs, rows, strict=True):
        assert f.type is {"int": int, "real": float, "str": str}[v.type], v.name
        if v.required:
            assert f.default is MISSING, v.name
        else:
            assert f.default == v.default, v.name
    assert inputs.REQUIRED_VARIABLES == ("tf", "gam", "n", "nnopt")
    assert len(inputs.INPUT_VARIABLES) == 32
    assert inputs.KNOWN_INAMES == variables.KNOWN_INAMES


def test_fortran_includes_hold_every_variable() -> None:
    """The generated includes declare each variable with the table's default."""
    inc = variables.fortran_includes()
    decl = inc["input_table.inc"]
    for v in variables.VARIABLES:
        assert re.search(rf"::\s*{v.fname}\s*=", decl), v.name
    assert "real(dp), public :: treloff = 1.0e30_dp" in decl
    assert "integer, public :: nnmax = 200" in decl
    nml = inc["input_namelist.inc"]
    listed = re.sub(r"[&\s]", "", nml.split("namelist /input/")[1]).split(",")
    assert listed == [v.name for v in variables.VARIABLES if v.group == "input"]


def test_fortran_literals_read_back_exactly() -> None:
    for x in (4.0 / 3.0, 1.0e30, -2.0, 0.1, 1e-300):
        lit = variables._f_real(x)
        assert lit.endswith("_dp")
        assert float(lit[:-3]) == x


def test_params_and_meson_use_the_generated_includes() -> None:
    """params.f90 includes what meson's input_table target writes, keyed by the table's hash."""
    meson = (REPO / "meson.build").read_text()
    target = re.search(r"custom_target\(\s*'input_table',(.*?)\n\)", meson, flags=re.S)
    assert target, "meson.build has no input_table target"
    outputs = set(re.findall(r"'([a-z_]+\.inc)'", target.group(1)))
    assert outputs == set(variables.fortran_includes())
    assert "python/starcrash/variables.py" in re.search(
        r"generated_include_sources\s*=\s*\[([^\]]*)\]", meson).group(1)
    params = (REPO / "fortran" / "params.f90").read_text()
    assert set(re.findall(r"^\s*include\s+'([^']+)'", params, flags=re.M)) == outputs


def test_memory_guard_numbers_agree_with_the_core() -> None:
    """The bytes per particle, neighbour and FFT cell of inputs.py are those of parallel.f90."""
    src = (REPO / "fortran" / "parallel.f90").read_text()
    for name, value in (("particle", inputs._BYTES_PER_PARTICLE),
                        ("neighbour", inputs._BYTES_PER_NEIGHBOUR),
                        ("fft_cell", inputs._BYTES_PER_FFT_CELL)):
        m = re.search(rf"bytes_per_{name}\s*=\s*(\d+)", src)
        assert m and int(m.group(1)) == value, name


def test_readme_table_of_run_time_settings_is_the_table() -> None:
    assert variables.readme_table() in (REPO / "README.md").read_text()


def test_a_repeated_variable_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "sph.input"
    p.write_text(" &INPUT\n TF= 1.0 , GAM= 2.0 , N= 100 , NNOPT= 48, nnopt= 49 /\n")
    with pytest.raises(inputs.InputError, match=r"sph.input: NNOPT is given more than once$"):
        inputs.read_input(p)


def test_the_f2py_setter_takes_every_variable_of_the_table() -> None:
    """sc_set_input (fortran/api.f90) is the one hand-written list left (f2py needs explicit
    arguments): it must take the &INPUT variables of the table, in their order, plus QUIET."""
    src = (REPO / "fortran" / "api.f90").read_text()
    m = re.search(r"subroutine sc_set_input\(([^)]*)\)", src)
    assert m
    args = [a.strip() for a in m.group(1).replace("&", " ").split(",")]
    names = [v.name for v in variables.VARIABLES if v.group == "input"]
    assert args == names + ["quiet"]


# Validation V90 (README)
@pytest.mark.parametrize("nkernel", sorted(variables.KERNEL_NAMES))
def test_gradh_self_count_is_the_kernels_own_share(nkernel: int) -> None:
    """GRADH_SELF_COUNT is (32 pi/3) w(0) of the kernel (tests/sph_numpy.py, the core's
    sc_kernel); its text is that number to two decimals; the Python reader refuses NNOPT at or
    below it with NGRADH = 1 and accepts the next integer, NGRADH = 0 never applies the rule
    (starcrash.x: the corpus cases input_gradh_nnopt_*, tests/test_bad_inputs.py)."""
    import math

    import sph_numpy
    from corehelp import core

    count = variables.GRADH_SELF_COUNT[nkernel]
    w0_numpy = float(sph_numpy.kernel_w(np.zeros(1), nkernel)[0])
    w0_core = float(core().sc_kernel(np.zeros(1), nk=nkernel)[0][0])
    for w0 in (w0_numpy, w0_core):
        assert count == pytest.approx(32.0 * math.pi / 3.0 * w0, rel=1e-14)
    text = variables.GRADH_SELF_TEXT[nkernel]
    assert abs(float(text) - count) <= 0.005 and len(text.split(".")[1]) == 2
    assert math.floor(count) == math.floor(float(text))   # no integer in between
    check = inputs._CROSS_CHECKS["nnopt_above_self_count"]
    lowest = math.floor(count) + 1
    for ngradh, nnopt, refused in ((1, lowest - 1, True), (1, lowest, False),
                                   (0, lowest - 1, False)):
        run = inputs.RunInput(tf=1.0, gam=2.0, n=1000, nnopt=nnopt, ngradh=ngradh,
                              nkernel=nkernel)
        msg = check(run, True)
        assert (msg is not None) == refused, (ngradh, nnopt, msg)
        if refused:
            assert msg.startswith(f"NNOPT={nnopt} must be > {text} for NGRADH=1 with "
                                  f"NKERNEL={nkernel} ({variables.KERNEL_NAMES[nkernel]})")
    decl = variables.fortran_includes()["input_table.inc"]
    assert "gradh_self_count(0:2)" in decl and variables._f_real(count) in decl
