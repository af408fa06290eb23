"""The core's own SHA-256 / HMAC-SHA256 (hmac_sha256.hpp) against Python's hashlib and hmac."""

from __future__ import annotations

import hashlib
import hmac

from hypothesis import given, settings
from hypothesis import strategies as st

from telehaptic import core


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=300))
def test_sha256_matches_hashlib(data: bytes) -> None:
    assert core.sha256(data) == hashlib.sha256(data).digest()


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=200), st.binary(max_size=300))
def test_hmac_sha256_matches_the_standard_library(key: bytes, data: bytes) -> None:
    # Covers empty keys, keys shorter than, equal to and (hashed) longer than the 64-byte block.
    assert core.hmac_sha256(key, data) == hmac.new(key, data, hashlib.sha256).digest()


def test_block_boundary_lengths() -> None:
    for length in (0, 1, 55, 56, 57, 63, 64, 65, 119, 120, 127, 128, 129, 1000):
        data = bytes(range(256)) * 4
        assert core.sha256(data[:length]) == hashlib.sha256(data[:length]).digest(), length
    for key_length in (63, 64, 65):
        key = b"\x5a" * key_length
        assert core.hmac_sha256(key, b"m") == hmac.new(key, b"m", hashlib.sha256).digest()
