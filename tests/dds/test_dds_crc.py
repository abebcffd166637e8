"""CRC-32/MPEG-2 as Unitree's messages carry it: the catalogue check value, an independent bit-by-bit
reference, and the word order of Unitree's crc32_core over a struct image."""

import struct

import numpy as np
import pytest

from omnistair.dds.crc import CHECK, crc32_mpeg2, crc32_words, struct_crc


def bitwise_crc(data: bytes) -> int:
  """CRC-32/MPEG-2 the textbook way: each byte's bits most significant first into a 32-bit register."""
  crc = 0xFFFFFFFF
  for byte in data:
    for i in range(7, -1, -1):
      top = (crc >> 31) ^ ((byte >> i) & 1)
      crc = (crc << 1) & 0xFFFFFFFF
      if top:
        crc ^= 0x04C11DB7
  return crc


def unitree_word_crc(words) -> int:
  """Unitree's crc32_core as their SDK describes it: per uint32 word, 32 steps of 'shift, xor the
  polynomial if the top bit was set, xor it again if the word's next bit (from bit 31) is set'."""
  crc = 0xFFFFFFFF
  for w in words:
    for b in range(31, -1, -1):
      top = crc & 0x80000000
      crc = (crc << 1) & 0xFFFFFFFF
      if top:
        crc ^= 0x04C11DB7
      if (w >> b) & 1:
        crc ^= 0x04C11DB7
  return crc


def test_catalogue_check_value():
  assert CHECK == 0x0376E6E7
  assert crc32_mpeg2(b"123456789") == 0x0376E6E7
  assert bitwise_crc(b"123456789") == 0x0376E6E7  # the reference itself is right


@pytest.mark.parametrize("n", [0, 1, 2, 3, 4, 17, 255, 1000, 2088])
def test_table_driven_equals_bit_by_bit(n):
  data = np.random.default_rng(n).integers(0, 256, n, dtype=np.uint8).tobytes()
  assert crc32_mpeg2(data) == bitwise_crc(data)


def test_known_values_by_hand():
  assert crc32_mpeg2(b"") == 0xFFFFFFFF  # init, no final xor
  assert crc32_mpeg2(b"\x00\x00\x00\x00") == bitwise_crc(b"\x00" * 4)
  # one zero byte from init 0xFFFFFFFF: the register's top byte 0xFF shifted out eight times
  assert crc32_mpeg2(b"\x00") == bitwise_crc(b"\x00") == 0x4E08BFB4


def test_word_crc_is_mpeg2_over_big_endian_words():
  words = np.random.default_rng(1).integers(0, 2**32, 40, dtype=np.uint64).astype(np.uint32)
  want = unitree_word_crc([int(w) for w in words])
  assert crc32_words(words) == want
  assert crc32_mpeg2(words.astype(">u4").tobytes()) == want
  assert crc32_mpeg2(words.astype("<u4").tobytes()) != want  # the byte order matters


def test_struct_crc_covers_all_but_the_last_word():
  body = struct.pack("<2B2x" + "B3x5fI" * 2 + "5I", 0, 5, 1, 0.5, 0.0, 0.0, 40.0, 1.0, 0, 1, -0.5, 0, 0, 40, 1, 0,
                     0, 0, 0, 0, 0xDEADBEEF)
  words = struct.unpack(f"<{len(body) // 4}I", body)
  assert struct_crc(body) == unitree_word_crc(words[:-1])
  assert struct_crc(body[:-4] + b"\x00\x00\x00\x00") == struct_crc(body)  # the crc word is not covered
  with pytest.raises(ValueError, match="4-byte words"):
    struct_crc(body[:-1])
