"""Regenerate the corpus of bad run folders in this directory (tests/test_bad_inputs.py).

Each case is a folder with the run files (sph.input, sph.init, restart.sph, pos.sph, ...) and
``expected.txt``: one substring per line, every one of which must appear in the single error
line that both ``starcrash.x`` and ``starcrash run`` print (exit code 2, no file changed).
Run ``python tests/bad_inputs/make_corpus.py`` after changing a case; the output is
deterministic, and the test fails when the folders are out of date with this script.
"""

from __future__ import annotations

import hashlib
import re
import shutil
import struct
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

#: A valid sph.input for a small new 1es run (relaxation, fixed gravity box).
BASE: dict[str, str] = {
    "TF": "1.0", "DTOUT": "1.0", "GAM": "2.0", "N": "1000", "NNOPT": "48", "NAV": "0",
    "ALPHA": "0.0", "BETA": "0.0", "ETA2": "0.0", "NGR": "1",
    "XGRMIN": "-1.5", "XGRMAX": "1.5", "YGRMIN": "-1.5", "YGRMAX": "1.5",
    "ZGRMIN": "-1.5", "ZGRMAX": "1.5", "HMIN": "-1.0", "HMAX": "1.0", "NRELAX": "1",
    "TRELAX": "1.0", "SEP0": "3.0", "TRELOFF": "100.0",
}


def sph_input(**changes: str | None) -> str:
    """BASE in the legacy layout with values replaced (None removes the line) or added."""
    vals = dict(BASE)
    for k, v in changes.items():
        if v is None:
            vals.pop(k.upper(), None)
        else:
            vals[k.upper()] = v
    return " &INPUT\n" + "".join(f" {k}= {v} ,\n" for k, v in vals.items()) + " &END\n"


def sph_init(code: str) -> str:
    return f" &INITT\n INAME='{code}'\n &END\n"


def small_dump(realsize: int = 4, n: int = 3) -> bytes:
    """A valid little-endian dump of n particles (spec §10.4), built byte by byte."""
    r = "f" if realsize == 4 else "d"
    hdr = struct.pack("<2i6" + r + "3i" + r + "i3" + r + "i9" + r + "i" + r + "2i" + r + "6" + r,
                      n, 48, -1.0, 1.0, 2.0, 3.0, 1.0, 1.0, 0, n, 10, 0.5, 0, 0.0, 0.0, 0.0, 1,
                      -1.5, 1.5, -1.5, 1.5, -1.5, 1.5, 0.0, 0.0, 0.0, 0, 0.0, 0, 0, 1000.0,
                      *([0.0] * 6))
    rng = np.random.default_rng(7)
    recs = b""
    for _ in range(n):
        vals = rng.uniform(-0.5, 0.5, 21)
        vals[3], vals[4], vals[5], vals[12] = 1.0 / n, 0.3, 0.2, 0.6
        payload = struct.pack("<21" + r, *vals)
        recs += struct.pack("<i", len(payload)) + payload + struct.pack("<i", len(payload))
    trailer = struct.pack("<4i", 8, n, n, 8)
    return struct.pack("<i", len(hdr)) + hdr + struct.pack("<i", len(hdr)) + recs + trailer


def pos_text(n_header: int, n_lines: int) -> str:
    """pos.sph (spec §9.11): (2I6,4E15.7) header, then (7E15.7) lines."""
    def e(v: float) -> str:
        """Fortran E15.7: 0.ddddddd E+xx, right-justified."""
        mant = abs(v)
        if mant == 0:
            return "  0.0000000E+00"
        exp = int(np.floor(np.log10(mant))) + 1
        digits = int(round(mant / 10.0**exp * 1e7))
        if digits >= 10**7:
            digits //= 10
            exp += 1
        sign = "-" if v < 0 else ""
        return f"{sign}0.{digits:07d}E{'+' if exp >= 0 else '-'}{abs(exp):02d}".rjust(15)

    head = f"{n_header:6d}{48:6d}" + e(-1.0) + e(1.0) + e(2.0) + e(1.5)
    rng = np.random.default_rng(3)
    lines = [head]
    for _ in range(n_lines):
        x, y, z = rng.uniform(-0.5, 0.5, 3)
        lines.append("".join(e(v) for v in (x, y, z, 0.01, 0.2, 0.3, 0.6)))
    return "\n".join(lines) + "\n"


def flip(data: bytes, offset: int, value: bytes) -> bytes:
    return data[:offset] + value + data[offset + len(value):]


def cases() -> dict[str, tuple[dict[str, str | bytes], list[str]]]:
    """{case name: ({file name: contents}, [expected substrings])}."""
    new = {"sph.init": sph_init("1es")}
    c: dict[str, tuple[dict[str, str | bytes], list[str]]] = {}

    def add(name: str, files: dict[str, str | bytes], *expect: str) -> None:
        c[name] = (files, list(expect))

    def inp(name: str, *expect: str, **changes: str | None) -> None:
        add(name, {"sph.input": sph_input(**changes), **new}, *expect)

    # --- sph.input: syntax, names, types
    add("input_missing", dict(new), "sph.input: cannot read: No such file or directory")
    add("input_double_equals", {"sph.input": sph_input().replace("GAM= 2.0", "GAM= = 2.0"),
                                **new},
        "sph.input: malformed namelist file: misplaced '=' in the value of GAM")
    add("input_no_terminator", {"sph.input": sph_input().replace(" &END\n", ""), **new},
        "sph.input: malformed namelist file: End-of-file reached before end of namelist.")
    add("input_no_group", {"sph.input": sph_input().replace("&INPUT", "&INPT"), **new},
        "sph.input: no &INPUT namelist group found")
    add("input_array_syntax", {"sph.input": sph_input().replace("N= 1000", "N(1)= 1000"), **new},
        "sph.input: malformed namelist file: 'N(1)' is not a variable name")
    # a variable given twice (issue 16): refused, not the last value silently kept
    add("input_duplicate_variable",
        {"sph.input": sph_input().replace(" NNOPT= 48 ,\n", " NNOPT= 48, NNOPT=49\n"), **new},
        "sph.input: NNOPT is given more than once")
    add("input_duplicate_variable_other_case",
        {"sph.input": sph_input().replace(" TF= 1.0 ,\n", " TF= 1.0 ,\n tf= 2.0 ,\n"), **new},
        "sph.input: TF is given more than once")
    add("input_duplicate_null_value",
        {"sph.input": sph_input().replace(" NAV= 0 ,\n", " NAV= ,\n NAV= 1 ,\n"), **new},
        "sph.input: NAV is given more than once")
    add("init_duplicate_iname", {"sph.input": sph_input(),
                                 "sph.init": " &INITT\n INAME='1es'\n INAME='1em'\n &END\n"},
        "sph.init: INAME is given more than once")
    inp("input_unknown_variable", "sph.input: unknown variable 'XYZ'", xyz="3")
    inp("input_misspelled_variable", "sph.input: unknown variable 'NNOTP'", nnotp="48",
        nnopt=None)
    inp("input_missing_gam", "sph.input: missing required variable GAM", gam=None)
    inp("input_null_nnopt", "sph.input: missing required variable NNOPT", nnopt="")
    inp("input_real_for_integer", "sph.input: N=2.5 must be an integer", n="2.5")
    inp("input_exponent_for_integer", "sph.input: N=1000.0 must be an integer", n="1e3")
    inp("input_string_for_real", "sph.input: TF='ten' must be a real number", tf="'ten'")
    inp("input_word_for_real", "sph.input: GAM='two' must be a real number", gam="two")
    inp("input_logical_for_integer", "sph.input: NAV=.TRUE. must be an integer", nav=".true.")
    inp("input_two_values", "sph.input: NNOPT=48, 50 must be a single value", nnopt="48, 50")
    inp("input_repeat_count", "sph.input: TF=1.0, 1.0 must be a single value", tf="2*1.0")
    inp("input_integer_overflow", "sph.input: N=3000000000 does not fit a 32-bit integer",
        n="3000000000")
    inp("input_tf_nan", "sph.input: TF=nan must be finite", tf="NaN")
    inp("input_hmax_overflow", "sph.input: HMAX=inf must be finite", hmax="1.0e999")
    # every type is checked before any real's finiteness (in both readers)
    inp("input_type_error_after_nan", "sph.input: N=1.0, 1.0 must be a single value", tf="NaN",
        n="2*1.0")
    # --- sph.input: values
    inp("input_nav_5", "sph.input: NAV=5 not one of 0,1,2,3,4", nav="5")
    inp("input_ngr_negative", "sph.input: NGR=-1 must be >= 0", ngr="-1")
    inp("input_nrelax_3", "sph.input: NRELAX=3 not one of 0,1,2", nrelax="3")
    inp("input_gam_1", "sph.input: GAM=1.0 must be > 1", gam="1.0")
    inp("input_n_zero", "sph.input: N=0 must be >= 1", n="0")
    inp("input_n_negative", "sph.input: N=-5 must be >= 1", n="-5")
    inp("input_nnopt_equals_nnmax", "sph.input: NNOPT=200 must be < NNMAX=200", nnopt="200")
    inp("input_nnopt_above_nnmax", "sph.input: NNOPT=60 must be < NNMAX=50", nnopt="60",
        nnmax="50")
    inp("input_box_x_inverted", "sph.input: XGRMAX=-1.5 must be > XGRMIN=1.5 for NGR=1",
        xgrmin="1.5", xgrmax="-1.5")
    inp("input_box_z_empty", "sph.input: ZGRMAX=1.0 must be > ZGRMIN=1.0 for NGR=1",
        zgrmin="1", zgrmax="1")
    inp("input_ngr21_no_limit", "sph.input: XGRLIM=0.0 must be > 0 for NGR=21", ngr="21")
    inp("input_tf_zero", "sph.input: TF=0.0 must be > 0", tf="0")
    inp("input_trelax_zero", "sph.input: TRELAX=0.0 must be > 0 when NRELAX=1", trelax="0.0")
    inp("input_hmax_below_hmin", "sph.input: HMAX=0.5 must be >= HMIN=1.0", hmin="1.0",
        hmax="0.5")
    inp("input_amns_zero", "sph.input: AMNS=0.0 must be > 0", amns="0.0")
    inp("input_dumpbytes_6", "sph.input: DUMPBYTES=6 not one of 4,8", dumpbytes="6")
    inp("input_ngrav_odd", "sph.input: NGRAV=63 must be even and >= 8", ngrav="63")
    inp("input_nitch_zero", "sph.input: NITCH=0 must be >= 1", nitch="0")
    inp("input_checkmin_negative", "sph.input: CHECKMIN=-1.0 must be >= 0", checkmin="-1.0")
    inp("input_nkernel_3", "sph.input: NKERNEL=3 not one of 0,1,2", nkernel="3")
    inp("input_cn_zero", "sph.input: CN=0.0 must be in (0, 1]", cn="0.0")
    inp("input_cn_above_1", "sph.input: CN=1.5 must be in (0, 1]", cn="1.5")
    inp("input_ngradh_2", "sph.input: NGRADH=2 not one of 0,1", ngradh="2")
    inp("input_particleorder_2", "sph.input: PARTICLEORDER=2 not one of 0,1", particleorder="2")
    # NGRADH = 1 solves h for the neighbour number, to which the particle adds (32 pi/3) w(0)
    why = "to the neighbour number (4 pi/3)(2h)^3 n that h is solved for"
    inp("input_gradh_nnopt_20_c4",
        "sph.input: NNOPT=20 must be > 20.63 for NGRADH=1 with NKERNEL=2 (Wendland C4): the "
        "particle alone adds (32 pi/3) w(0) = 20.63 " + why, nnopt="20", ngradh="1", nkernel="2")
    inp("input_gradh_nnopt_28_c6",
        "sph.input: NNOPT=28 must be > 28.44 for NGRADH=1 with NKERNEL=1 (Wendland C6): the "
        "particle alone adds (32 pi/3) w(0) = 28.44 " + why, nnopt="28", ngradh="1", nkernel="1")
    inp("input_gradh_nnopt_10_spline",
        "sph.input: NNOPT=10 must be > 10.67 for NGRADH=1 with NKERNEL=0 (cubic spline): the "
        "particle alone adds (32 pi/3) w(0) = 10.67 " + why, nnopt="10", ngradh="1")
    inp("input_neos_2", "sph.input: NEOS=2 not one of 0,1", neos="2")
    inp("input_nintvar_0", "sph.input: NINTVAR=0 not one of 1,2", nintvar="0")
    inp("input_meanmu_zero", "sph.input: MEANMU=0.0 must be > 0", meanmu="0.0")
    inp("input_munit_negative", "sph.input: MUNIT=-1.0 must be > 0", munit="-1.0")
    inp("input_runit_zero", "sph.input: RUNIT=0.0 must be > 0", runit="0.0")
    inp("input_nintvar_without_gradh",
        "sph.input: NINTVAR=2 needs NGRADH=1 (the energy equation of the variational "
        "formulation); NGRADH=0", nintvar="2")
    inp("input_neos_without_nintvar",
        "sph.input: NEOS=1 needs NINTVAR=2 (gas + radiation has no entropic variable A with "
        "P = A rho^GAM); NINTVAR=1", neos="1", ngradh="1")
    inp("input_mco_without_hco", "sph.input: HCO=0.0 must be > 0 when MCO=0.1 (the core's "
        "softening length)", mco="0.1", ngradh="1")
    inp("input_mco_without_gradh", "sph.input: MCO=0.1 needs NGRADH=1 and NGR > 0 (the point "
        "masses move with the kick-drift-kick of NGRADH=1 and act by gravity); NGRADH=0, NGR=1",
        mco="0.1", hco="0.05")
    inp("input_densityexponent_zero", "sph.input: DENSITYEXPONENT=0.0 must be in (0, 1]",
        densityexponent="0.0")
    inp("input_secode_2", "sph.input: STELLAREVOLUTIONCODETYPE=2 not one of 1",
        stellarevolutioncodetype="2")
    inp("input_profilefile_number", "sph.input: PROFILEFILE=3 must be a character string",
        profilefile="3")
    inp("input_memory_particles", "sph.input: N=2000000000 needs at least",
        "of memory per MPI rank", n="2000000000")
    inp("input_memory_gravity_grid", "sph.input: NGRAV=2048 needs at least",
        "per MPI rank for the gravity grid", ngrav="2048")
    # --- sph.init and the files of a setup
    add("init_missing", {"sph.input": sph_input()},
        "sph.init: cannot read: No such file or directory")
    add("init_unknown_iname", {"sph.input": sph_input(), "sph.init": sph_init("xyz")},
        "sph.init: unknown INAME 'xyz' (known: 1em, 1es, 2cs")
    add("init_integer_iname", {"sph.input": sph_input(),
                               "sph.init": " &INITT\n INAME=5\n &END\n"},
        "sph.init: INAME=5 must be a character string")
    add("init_malformed", {"sph.input": sph_input(),
                           "sph.init": " &INITT\n INAME= = '1es'\n &END\n"},
        "sph.init: malformed namelist file: misplaced '=' in the value of INAME")
    add("setup_2cr_without_pos", {"sph.input": sph_input(), "sph.init": sph_init("2cr")},
        "pos.sph: not found (needed by INAME '2cr' in sph.init)")
    add("setup_2i1_without_axes", {"sph.input": sph_input(), "sph.init": sph_init("2i1"),
                                   "pos.sph": pos_text(4, 4)},
        "axes1.sph: not found (needed by INAME '2i1' in sph.init)")
    add("setup_2i1_without_pos", {"sph.input": sph_input(), "sph.init": sph_init("2i1"),
                                  "axes1.sph": "  0.1000000E+01  0.9000000E+00  0.8000000E+00\n"},
        "pos.sph: not found (needed by INAME '2i1' in sph.init)")
    add("setup_pos_count_mismatch", {"sph.input": sph_input(), "sph.init": sph_init("2cr"),
                                     "pos.sph": pos_text(5, 3)},
        "pos.sph: header N=5 but 3 particle lines follow")
    add("setup_1es_nrelax_2", {"sph.input": sph_input(nrelax="2"), "sph.init": sph_init("1es")},
        "sph.input: NRELAX=2 not one of 0,1 for INAME '1es'")
    add("setup_2qs_gam_4_3", {"sph.input": sph_input(gam="1.3333333333333333"),
                              "sph.init": sph_init("2qs")},
        "sph.input: GAM=1.3333333333333333 must be > 4/3 for INAME '2qs'")
    add("setup_axes_zero", {"sph.input": sph_input(), "sph.init": sph_init("2i1"),
                            "pos.sph": pos_text(4, 4),
                            "axes1.sph": "  0.1000000E+01  0.0000000E+00  0.8000000E+00\n"},
        "axes1.sph: the axis ratios must be finite and > 0")
    hy1 = {"sph.init": sph_init("hy1"), "pos.sph": pos_text(60, 60)}
    add("setup_hy1_vpeak_with_e0",
        {"sph.input": sph_input(e0="0.5", rp="0.5", vpeak="0.3", ngr="2"), **hy1},
        "sph.input: VPEAK=0.3 must be 0 for INAME 'hy1' with E0=0.5 (RP and E0 fix the orbit "
        "and its speed at infinity)")
    add("setup_hy1_sep0_beyond_apocentre",
        {"sph.input": sph_input(e0="0.5", rp="1.0", sep0="5.0", ngr="2", nrelax="0"), **hy1},
        "hy1: &INPUT SEP0 = 5.00000E+00 must be <= the apocentre RP (1+E0)/(1-E0) = "
        "3.00000E+00 of the orbit of E0 = 5.00000E-01 (or 0: the setup chooses it)")
    # --- restart.sph
    good = small_dump()
    rin = {"sph.input": sph_input(nnopt="2")}  # NNOPT below the N=3 of the dumps
    hlen = 148 + 8
    plen = 84 + 8
    add("input_gam_below_1_restart", {"sph.input": sph_input(gam="0.5", nnopt="2"),
                                      "restart.sph": good},
        "sph.input: GAM=0.5 must be > 1")
    add("dump_truncated", {**rin, "restart.sph": good[:-20]},
        "restart.sph: truncated: expected 448 bytes for N=3, found 428")
    add("dump_truncated_header", {**rin, "restart.sph": good[:100]},
        "restart.sph: truncated: header record needs 156 bytes, found 100")
    add("dump_trailing_data", {**rin, "restart.sph": good + b"\0" * 8},
        "restart.sph: trailing data: expected 448 bytes for N=3, found 456")
    add("dump_bad_header_marker", {**rin, "restart.sph": flip(good, 152, struct.pack("<i", 140))},
        "restart.sph: record 1: bad record marker")
    add("dump_bad_particle_marker",
        {**rin, "restart.sph": flip(good, hlen + plen, struct.pack("<i", 80))},
        "restart.sph: record 3: bad record marker")
    add("dump_bad_trailer_marker",
        {**rin, "restart.sph": flip(good, hlen + 3 * plen, struct.pack("<i", 12))},
        "restart.sph: record 5: bad record marker")
    add("dump_trailer_n", {**rin, "restart.sph": flip(good, hlen + 3 * plen + 4,
                                                       struct.pack("<i", 4))},
        "restart.sph: trailer N=4 disagrees with header N=3")
    add("dump_trailer_nleft", {**rin, "restart.sph": flip(good, hlen + 3 * plen + 8,
                                                           struct.pack("<i", 2))},
        "restart.sph: trailer NLEFT=2 disagrees with header NLEFT=3")
    # a dump changed after it was written (one flipped byte of particle 2's X), beside the
    # checksum of the good dump (issue 16: refused, naming the file), and a malformed checksum
    good_digest = hashlib.sha256(good).hexdigest()
    add("dump_checksum_mismatch",
        {**rin, "restart.sph": flip(good, hlen + plen + 4, b"\x7f"),
         "restart.sph.sha256": f"{good_digest}  restart.sph\n"},
        "restart.sph: does not match its checksum in",
        "restart.sph.sha256 (changed after it was written")
    add("dump_checksum_file_malformed",
        {**rin, "restart.sph": good, "restart.sph.sha256": "not a digest  restart.sph\n"},
        "restart.sph.sha256: not a checksum file")
    add("dump_header_n_zero", {**rin, "restart.sph": flip(good, 4, struct.pack("<i", 0))},
        "restart.sph: header N=0 must be >= 1")
    add("dump_other_format", {**rin, "restart.sph": b"\x89HDF\r\n\x1a\n" + bytes(range(256)) * 4},
        "restart.sph: not a StarCrash dump (first record length")
    add("dump_text_file", {**rin, "restart.sph": sph_input()},
        "restart.sph: not a StarCrash dump (first record length")
    add("dump_empty", {**rin, "restart.sph": b""},
        "restart.sph: not a StarCrash dump (file has only 0 bytes)")
    add("dump_nan_position", {**rin, "restart.sph": flip(good, hlen + plen + 4,
                                                          struct.pack("<f", float("nan")))},
        "restart.sph: particle 2: X=nan is not finite")
    add("dump_nnopt_above_n", {"sph.input": sph_input(), "restart.sph": good},
        "sph.input: NNOPT=48 must be below the N=3 particles of restart.sph")
    good8 = small_dump(8)
    add("dump_8byte_truncated", {**rin, "restart.sph": good8[:-1]},
        "restart.sph: truncated: expected 808 bytes for N=3, found 807")
    return c


def write_corpus(root: Path = HERE) -> list[str]:
    """Write every case under ``root`` (removing stale case folders); return the names."""
    all_cases = cases()
    for old in root.iterdir():
        if old.is_dir() and old.name not in all_cases and not old.name.startswith("_"):
            shutil.rmtree(old)
    for name, (files, expect) in all_cases.items():
        d = root / name
        if d.exists():
            shutil.rmtree(d)
        d.mkdir()
        for fname, content in files.items():
            data = content.encode("ascii") if isinstance(content, str) else content
            (d / fname).write_bytes(data)
        assert not any(re.search(r"\s$", e) for e in expect), name
        (d / "expected.txt").write_text("".join(e + "\n" for e in expect))
    return sorted(all_cases)


if __name__ == "__main__":
    names = write_corpus()
    print(f"{len(names)} cases written to {HERE}", file=sys.stderr)
