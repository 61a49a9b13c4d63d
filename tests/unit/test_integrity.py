"""The checksums of bridges.integrity against published check values and a third-party
implementation (crccheck, pure Python, written from the CRC catalogue)."""

import random

import pytest

from bridges.integrity import Corrupt, crc8, crc8_update, crc32c, seal, unseal

pytestmark = pytest.mark.unit


def test_check_values_of_the_crc_catalogue():
    # Greg Cook's catalogue of parametrised CRC algorithms: CRC-32/ISCSI check 0xE3069283,
    # CRC-8/SAE-J1850 check 0x4B (the input b"123456789")
    assert crc32c(b"123456789") == 0xE3069283
    assert crc8(b"123456789") == 0x4B


def test_against_crccheck_on_random_data():
    crc = pytest.importorskip("crccheck.crc")
    rng = random.Random(7)
    for n in list(range(0, 70)) + [500, 4096]:
        data = bytes(rng.getrandbits(8) for _ in range(n))
        assert crc32c(data) == crc.Crc32c.calc(data)
        assert crc8(data) == crc.Crc8SaeJ1850.calc(data)


def test_crc8_in_pieces_equals_crc8_of_the_whole():
    data = bytes(range(40))
    reg = 0xFF
    for k in range(0, 40, 8):
        reg = crc8_update(data[k:k + 8], reg)
    assert reg ^ 0xFF == crc8(data)


def test_seal_round_trip_and_every_single_bit_flip_caught():
    msg = seal(b"formation" * 5)
    assert bytes(unseal(msg)) == b"formation" * 5
    for i in range(8 * len(msg)):
        bad = bytearray(msg)
        bad[i // 8] ^= 1 << (i % 8)
        with pytest.raises(Corrupt):
            unseal(bytes(bad))
    with pytest.raises(Corrupt):
        unseal(b"abc")


def test_the_key_derivation_is_rfc_5869_hkdf_sha256():
    """The published test vectors of RFC 5869 (A.1 and A.3: an empty salt and info)."""
    from bridges.auth import _hkdf

    okm = _hkdf(bytes([0x0B] * 22), bytes(range(13)), bytes(range(0xF0, 0xFA)), 42)
    assert okm.hex() == ("3cb25f25faacd57a90434f64d0362f2a2d2d0a90cf1a5a4c5db02d56ecc4c5bf34007208d5b887185865")
    assert _hkdf(bytes([0x0B] * 22), b"", b"", 42).hex() == (
        "8da4e775a563c18f715f802a063c5a31b8a11f5c5ee1879ec3454e5f3c738d2d9d201395faa4b61a96c8")


def test_the_tag_is_keyed_blake2b_and_both_ends_derive_the_same_keys():
    """The tag against hashlib's BLAKE2b with the key and a 16-byte digest (RFC 7693); an
    X25519 exchange gives the master's send key as the server's receive key and back, and a
    key file changes them."""
    import hashlib

    from bridges.auth import Exchange, Forged, check, tag

    key, body = bytes(range(32)), b"FC" + bytes(100)
    assert tag(key, body) == hashlib.blake2b(body, key=key, digest_size=16).digest()
    check(key, body, tag(key, body))
    with pytest.raises(Forged):
        check(key, body, tag(bytes(32), body))
    m, s = Exchange(), Exchange()
    ms, mr = m.keys(s.offer(), 7, master=True)
    ss, sr = s.keys(m.offer(), 7, master=False)
    assert (ms, mr) == (sr, ss) and ms != mr
    m2, s2 = Exchange(b"k" * 32), Exchange(b"k" * 32)
    assert m2.keys(s2.offer(), 7, master=True) == s2.keys(m2.offer(), 7, master=False)[::-1]
    assert m2.keys(s2.offer(), 7, master=True) != Exchange().keys(s2.offer(), 7, master=True)
