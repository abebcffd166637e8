"""The G1's handheld remote as ``LowState_.wireless_remote`` carries it (40 bytes).

Layout (Unitree's ``xRockerBtnDataStruct``, little-endian): ``head[2]``, a 16-bit key field (bit 0 R1,
1 L1, 2 start, 3 select, 4 R2, 5 L2, 6 F1, 7 F2, 8 A, 9 B, 10 X, 11 Y, 12 up, 13 right, 14 down,
15 left), then the floats ``lx``, ``rx``, ``ry``, ``L2``, ``ly`` in [-1, 1], then 16 idle bytes.

:class:`RemoteKeys` keeps the previous key field so that a press is seen once (its rising edge).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

KEYS = ("R1", "L1", "start", "select", "R2", "L2", "F1", "F2", "A", "B", "X", "Y", "up", "right", "down", "left")


@dataclass(frozen=True)
class Remote:
  keys: int  # the 16-bit key field
  lx: float
  rx: float
  ry: float
  ly: float

  def pressed(self, name: str) -> bool:
    return bool(self.keys >> KEYS.index(name) & 1)


def decode_remote(raw: bytes) -> Remote:
  """The remote of 40 ``wireless_remote`` bytes (sticks clipped to [-1, 1]; non-finite read as 0)."""
  if len(raw) < 24:
    raise ValueError(f"wireless_remote of {len(raw)} bytes, needs 24")
  keys = struct.unpack_from("<H", raw, 2)[0]
  lx, rx, ry, _l2, ly = (float(np.clip(v, -1.0, 1.0)) if np.isfinite(v) else 0.0
                         for v in struct.unpack_from("<5f", raw, 4))
  return Remote(keys, lx, rx, ry, ly)


def encode_remote(keys: tuple[str, ...] = (), lx: float = 0.0, rx: float = 0.0, ry: float = 0.0,
                  ly: float = 0.0) -> bytes:
  """40 ``wireless_remote`` bytes with the named keys held (the tests' remote; the bridge sends none)."""
  field = sum(1 << KEYS.index(k) for k in keys)
  return b"\x00\x00" + struct.pack("<H5f", field, lx, rx, ry, 0.0, ly) + b"\x00" * 16


class RemoteKeys:
  """Rising edges of the remote's keys."""

  def __init__(self):
    self.prev = 0

  def update(self, r: Remote) -> set[str]:
    new = r.keys & ~self.prev
    self.prev = r.keys
    return {k for i, k in enumerate(KEYS) if new >> i & 1}
