"""CRC-32/MPEG-2 (poly 0x04C11DB7, init 0xFFFFFFFF, MSB first, no reflection, no final xor), vectorized.

Unitree's low-level messages carry a CRC of the message as a C struct (little-endian, natural C
alignment, padding zeroed) without its last word (the ``crc`` field itself). Their ``crc32_core``
walks the struct as ``uint32`` words and feeds each word's bits most significant first; that is
CRC-32/MPEG-2 over the bytes of each word in big-endian order (:func:`crc32_words`).

The CRC is linear over GF(2): the CRC of an n-byte message is the CRC of n zero bytes (the init
value's part) XOR, for every byte, that byte's part given the number of bytes after it. Both parts
are tabulated once (:class:`_Tables`), so a CRC is one gather and one XOR reduction in numpy
instead of a Python loop over bytes (the 1000-byte ``LowCmd_`` in a few microseconds).
"""

from __future__ import annotations

import threading

import numpy as np

POLY = 0x04C11DB7
INIT = 0xFFFFFFFF
CHECK = 0x0376E6E7
"""The catalogue check value: CRC-32/MPEG-2 of b"123456789"."""


def _byte_table() -> np.ndarray:
  """crc of each single byte b (init 0): the byte in the top 8 bits, shifted through 8 bits. [256] uint32"""
  c = np.arange(256, dtype=np.uint64) << np.uint64(24)
  for _ in range(8):
    top = (c >> np.uint64(31)) & np.uint64(1)
    c = ((c << np.uint64(1)) & np.uint64(0xFFFFFFFF)) ^ (top * np.uint64(POLY))
  return c.astype(np.uint32)


class _Tables:
  """Per position tables for messages up to ``capacity`` bytes, grown on demand."""

  def __init__(self):
    self.byte = _byte_table()
    self.capacity = 0
    self.after = np.zeros((0, 256), np.uint32)  # [k, b]: part of byte b followed by k zero bytes (init 0)
    self.zeros = np.zeros(1, np.uint32)  # [n]: crc of n zero bytes with init INIT
    self.zeros[0] = INIT
    self._lock = threading.Lock()
    self._rows: dict[int, np.ndarray] = {}

  def rows(self, n: int) -> np.ndarray:
    """Flat indices of the rows of an n-byte message's bytes (the number of bytes after each, x 256). [n]"""
    r = self._rows.get(n)
    if r is None:
      self.ensure(n)
      r = self._rows[n] = (np.arange(n - 1, -1, -1, dtype=np.intp) * 256)
    return r

  def _shift(self, c: np.ndarray) -> np.ndarray:
    """c after one more zero byte: (c << 8) ^ byte[c >> 24]."""
    return ((c << np.uint32(8)) & np.uint32(0xFFFFFFFF)) ^ self.byte[c >> np.uint32(24)]

  def ensure(self, n: int) -> None:
    if n <= self.capacity:
      return
    with self._lock:
      if n <= self.capacity:
        return
      cap = max(n, 2 * self.capacity, 64)
      after = np.empty((cap, 256), np.uint32)
      zeros = np.empty(cap + 1, np.uint32)
      k0 = self.capacity
      after[:k0] = self.after
      zeros[:k0 + 1] = self.zeros
      if k0 == 0:
        after[0] = self.byte
      for k in range(max(k0, 1), cap):
        after[k] = self._shift(after[k - 1])
      for k in range(k0 + 1, cap + 1):
        zeros[k] = self._shift(zeros[k - 1:k])[0]
      self.after, self.zeros, self.capacity = after, zeros, cap
      self.flat = after.reshape(-1)


_TABLES = _Tables()


def crc32_mpeg2(data) -> int:
  """CRC-32/MPEG-2 of a bytes-like object (or a uint8 array)."""
  b = np.frombuffer(data, np.uint8) if not isinstance(data, np.ndarray) else data.view(np.uint8).reshape(-1)
  n = b.size
  if n == 0:
    return INIT
  rows = _TABLES.rows(n)
  return int(_TABLES.zeros[n] ^ np.bitwise_xor.reduce(_TABLES.flat[rows + b]))


def crc32_words(words: np.ndarray) -> int:
  """Unitree's ``crc32_core`` over uint32 words: each word's bits fed most significant first."""
  w = np.ascontiguousarray(words, dtype=np.uint32)
  return crc32_mpeg2(w.astype(">u4").view(np.uint8))


def struct_crc(buf) -> int:
  """The CRC a Unitree message carries: :func:`crc32_words` over a little-endian C struct image without
  its last 4-byte word (``buf`` length a multiple of 4)."""
  b = np.frombuffer(buf, np.uint8) if not isinstance(buf, np.ndarray) else buf.view(np.uint8).reshape(-1)
  if b.size % 4 or b.size < 4:
    raise ValueError(f"a struct image of {b.size} bytes is not a whole number of 4-byte words")
  return crc32_words(b[:-4].view("<u4"))
