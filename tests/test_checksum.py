"""The SHA-256 of the checksum files beside the dumps (fortran/sha256.c) against hashlib.

The core hashes every dump it writes (module checksum). Its C code has two compression
functions, the portable one and, on x86-64 CPUs with the SHA extensions, one with the SHA-NI
instructions, chosen at run time; both must give the FIPS 180-4 digest for every length, also
when the data come in pieces that split the 64-byte blocks and the padding anywhere.
"""

from __future__ import annotations

import ctypes
import hashlib

import numpy as np
import pytest

from corehelp import core

# the lengths around the block (64) and padding (56) boundaries, and longer ones
LENGTHS = [0, 1, 55, 56, 57, 63, 64, 65, 119, 120, 127, 128, 129, 1000, 4096, 100_003]


def _library() -> ctypes.CDLL:
    lib = ctypes.CDLL(core().__file__)
    lib.sc_sha256_update.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int64]
    lib.sc_sha256_select.argtypes = [ctypes.c_int]
    return lib


def _digest(lib: ctypes.CDLL, data: bytes, pieces: list[int]) -> str:
    state = ctypes.create_string_buffer(lib.sc_sha256_state_bytes())
    lib.sc_sha256_init(state)
    start = 0
    for size in pieces:
        lib.sc_sha256_update(state, data[start:start + size], size)
        start += size
    hexdigest = ctypes.create_string_buffer(64)
    lib.sc_sha256_final(state, hexdigest)
    return hexdigest.raw.decode()


# Validation V123 (README)
@pytest.mark.parametrize("portable", [1, 0])
def test_digests_equal_hashlib(portable: int) -> None:
    """Every length of LENGTHS, random bytes, in one piece, as 1 + the rest, and in thirds:
    the digest equals hashlib's, with the portable compression and with the SHA-NI one (where
    the CPU has no SHA extensions, both selections run the portable one)."""
    lib = _library()
    rng = np.random.default_rng(2026)
    try:
        ni = lib.sc_sha256_select(portable)
        assert ni in (0, 1) and (ni == 0 or not portable)
        for n in LENGTHS:
            data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
            expect = hashlib.sha256(data).hexdigest()
            for pieces in ([n], [min(1, n), n - min(1, n)], [n // 3, n // 3, n - 2 * (n // 3)]):
                assert _digest(lib, data, pieces) == expect, (portable, n, pieces)
    finally:
        lib.sc_sha256_select(0)
