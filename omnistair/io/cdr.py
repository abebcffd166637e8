"""CDR bytes field by field: the one reader and writer under omnistair's message codecs and bag readers.

ROS 2 messages are XCDR1 (plain CDR): a 4-byte encapsulation header (byte 1: 1 little-, 0 big-endian),
then the fields in order, each primitive aligned to its size (at most 8) counted from the start of the
body, strings as a uint32 length that counts a terminating NUL. :class:`CdrReader` and
:class:`CdrWriter` do that; the reader also walks the packed little-endian records of an mcap file or a
ROS 1 message (``aligned=False``, strings without a NUL: :meth:`CdrReader.sized`).

A ROS time (``builtin_interfaces/Time``: int32 ``sec``, uint32 ``nanosec`` in [0, 1e9)) is made of float
seconds by :func:`seconds_to_stamp`, the one place that rounds and carries. :func:`frame_sample` and
:func:`sample_body` put on and take off the encapsulation header (the G1's fixed-layout messages use them too).
"""

from __future__ import annotations

import math
import struct

import numpy as np

ENCAPSULATION_CDR_LE = b"\x00\x01\x00\x00"
"""XCDR1 little-endian encapsulation header (what ROS 2 sends)."""
NS_PER_S = 1_000_000_000
_INT32 = (-(1 << 31), (1 << 31) - 1)


def seconds_to_stamp(t: float) -> tuple[int, int]:
  """(sec, nanosec) of ``t`` s, rounded to the nearest nanosecond: nanosec in [0, 1e9) (a rounding up to a whole
  second carries into sec: 1.9999999999 -> (2, 0)); a negative ``t`` has sec = floor(t) (-0.5 -> (-1, 500000000)).
  ValueError when ``t`` is not finite or its sec does not fit an int32."""
  t = float(t)
  if not math.isfinite(t):
    raise ValueError(f"a stamp needs a finite time, got {t} s")
  sec = math.floor(t)
  nsec = round((t - sec) * NS_PER_S)
  if nsec >= NS_PER_S:
    sec, nsec = sec + 1, nsec - NS_PER_S
  if not _INT32[0] <= sec <= _INT32[1]:
    raise ValueError(f"time {t} s does not fit a ROS stamp (int32 seconds)")
  return sec, nsec


def stamp_to_seconds(sec: int, nanosec: int) -> float:
  """Float seconds of a ROS stamp."""
  return float(sec) + 1e-9 * float(nanosec)


def byte_view(raw) -> memoryview:
  """A flat unsigned-byte memoryview of ``raw`` (bytes, bytearray, memoryview or a numpy array), no copy."""
  view = memoryview(raw)
  return view if view.format == "B" and view.ndim == 1 else view.cast("B")


def frame_sample(body: bytes, pad_to: int = 4) -> bytes:
  """A serialized sample: the little-endian encapsulation header and ``body``, zero-padded to a multiple of
  ``pad_to`` bytes (4: as a DDS DataWriter sends it; 1: as rosbags serializes it)."""
  return ENCAPSULATION_CDR_LE + body + b"\x00" * (-len(body) % pad_to)


def sample_body(raw):
  """The body of a serialized little-endian CDR sample (the bytes after its encapsulation header) as a uint8
  array, no copy; ValueError for anything else."""
  return np.frombuffer(CdrReader.of_sample(raw).buf, np.uint8)[4:]


class CdrReader:
  """Reads the fields of ``buf[pos:end]`` one after another, in byte order ``order`` ('<' or '>'); with
  ``aligned`` each primitive first skips to a multiple of its size counted from ``origin`` (the start of a
  CDR body). Running past ``end`` raises ValueError naming the field. ``buf`` is any buffer (bytes,
  memoryview, mmap); :meth:`take` returns a slice of it."""

  __slots__ = ("buf", "pos", "end", "origin", "order", "aligned")

  def __init__(self, buf, pos: int = 0, end: int | None = None, order: str = "<", aligned: bool = True,
               origin: int | None = None):
    self.buf, self.pos, self.end = buf, pos, len(buf) if end is None else end
    self.origin = pos if origin is None else origin
    self.order, self.aligned = order, aligned

  @classmethod
  def of_sample(cls, raw, big_endian: bool = False) -> "CdrReader":
    """A reader of a serialized sample's body (``raw`` after its encapsulation header); ValueError for anything
    but plain CDR, little-endian unless ``big_endian``."""
    buf = byte_view(raw)
    if len(buf) < 4 or buf[0] != 0 or buf[1] not in ((0, 1) if big_endian else (1,)):
      kind = "plain CDR" if big_endian else "a little-endian CDR sample"
      raise ValueError(f"not {kind} (header {bytes(buf[:4]).hex()})")
    return cls(buf, 4, order="<" if buf[1] == 1 else ">")

  def align(self, n: int) -> None:
    """Skip to the next multiple of n bytes from the origin (nothing when not ``aligned``)."""
    if self.aligned:
      self.pos += -(self.pos - self.origin) % n

  def take(self, n: int, what: str = "field"):
    """The next n bytes (no alignment)."""
    if n < 0 or self.pos + n > self.end:
      raise ValueError(f"{what} of {n} bytes at byte {self.pos} runs past the end ({self.end})")
    p = self.pos
    self.pos += n
    return self.buf[p:p + n]

  def unpack(self, fmt: str, size: int, align: int) -> tuple:
    """``struct`` format ``fmt`` (``size`` bytes, in the reader's byte order) after aligning to ``align``."""
    self.align(align)
    if self.pos + size > self.end:
      raise ValueError(f"{fmt!r} field of {size} bytes at byte {self.pos} runs past the end ({self.end})")
    v = struct.unpack_from(self.order + fmt, self.buf, self.pos)
    self.pos += size
    return v

  def u8(self) -> int:
    return self.unpack("B", 1, 1)[0]

  def u16(self) -> int:
    return self.unpack("H", 2, 2)[0]

  def u32(self) -> int:
    return self.unpack("I", 4, 4)[0]

  def i32(self) -> int:
    return self.unpack("i", 4, 4)[0]

  def u64(self) -> int:
    return self.unpack("Q", 8, 8)[0]

  def f64(self, n: int = 1) -> tuple:
    return self.unpack(f"{n}d", 8 * n, 8)

  def sized(self, what: str = "field"):
    """A uint32 length, then that many bytes (an mcap or ROS 1 string or blob: no NUL)."""
    return self.take(self.u32(), what)

  def string(self, errors: str = "strict", what: str = "string") -> str:
    """A CDR string: a uint32 length that counts the terminating NUL, then the bytes."""
    n = self.u32()
    if n == 0 or self.pos + n > self.end:
      raise ValueError(f"CDR {what} of length {n} does not fit the {self.end - self.origin} bytes")
    return bytes(self.take(n)[:n - 1]).decode("utf-8", errors)

  def stamp(self) -> float:
    """A ``builtin_interfaces/Time`` in float seconds."""
    sec = self.i32()
    return stamp_to_seconds(sec, self.u32())


class CdrWriter:
  """Writes CDR fields one after another, little-endian, each primitive aligned to its size from the start of
  the body; :meth:`sample` is the serialized message."""

  def __init__(self):
    self.parts: list[bytes] = []
    self.pos = 0

  def put(self, data: bytes, align: int = 1) -> None:
    """``data`` after zero padding to a multiple of ``align`` bytes."""
    pad = -self.pos % align
    if pad:
      self.parts.append(b"\x00" * pad)
    self.parts.append(data)
    self.pos += pad + len(data)

  def align(self, n: int) -> None:
    self.put(b"", n)

  def pack(self, fmt: str, align: int, *v) -> None:
    self.put(struct.pack("<" + fmt, *v), align)

  def u8(self, v: int) -> None:
    self.pack("B", 1, v)

  def u32(self, v: int) -> None:
    self.pack("I", 4, v)

  def u64(self, v: int) -> None:
    self.pack("Q", 8, v)

  def f64(self, *v: float) -> None:
    self.pack(f"{len(v)}d", 8, *v)

  def string(self, s: str) -> None:
    e = s.encode() + b"\x00"
    self.u32(len(e))
    self.put(e)

  def stamp(self, t: float) -> None:
    """``t`` s as a ``builtin_interfaces/Time`` (:func:`seconds_to_stamp`)."""
    self.pack("iI", 4, *seconds_to_stamp(t))

  def sample(self, pad_to: int = 4) -> bytes:
    """The encapsulation header and the body, zero-padded to a multiple of ``pad_to`` bytes (4: as a DDS
    DataWriter sends it; 1: as rosbags serializes it)."""
    return frame_sample(b"".join(self.parts), pad_to)
