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
