"""Byte layouts of fixed-size IDL structs, derived from their cyclonedds dataclasses, for numpy codecs.

cyclonedds' Python (de)serializer builds one Python object per field: about 1 ms for a G1 ``LowCmd_``
or ``LowState_`` (35 motors), too slow for 500 Hz. A :class:`Layout` gives, for every leaf field of a
fixed-size struct (primitives, fixed arrays, nested structs and arrays of them; no strings or
sequences), its dtype and the byte offset of each element, so a whole message is read or written
with a few numpy gathers and scatters. Two layouts of the same struct are used:

* ``"cdr"``: the XCDR1 body (after the 4-byte encapsulation header) as DDS sends it: every
  primitive aligned to its size (at most 8) from the start of the body, structs neither aligned nor
  padded;
* ``"c"``: the C struct in memory (what Unitree's CRC covers): every primitive aligned to its size,
  a struct aligned to its largest member and its size padded to a multiple of it.

Leaves are named by their dotted path (``motor_cmd.q``); an array of structs adds leading
dimensions to the offsets of its leaves (``motor_cmd.q``: [35]; ``motor_state.temperature``: [35, 2]).
The tests check both layouts against cyclonedds' serializer and ``struct`` formats.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass

import numpy as np
from cyclonedds.idl.types import array as _idl_array

PRIMITIVES = {"bool": "?", "uint8": "u1", "int8": "i1", "byte": "u1", "char": "u1", "int16": "i2", "uint16": "u2",
              "int32": "i4", "uint32": "u4", "int64": "i8", "uint64": "u8", "float32": "f4", "float64": "f8"}
_PLAIN = {bool: "?", int: "<i8", float: "<f8"}
"""Plain Python annotations as cyclonedds reads them (bool, int64, float64)."""


@dataclass(frozen=True)
class Leaf:
  dtype: np.dtype  # little-endian primitive
  offsets: np.ndarray  # int [*dims], byte offset of each element
  index: np.ndarray  # int [*dims], offsets // itemsize (every offset is a multiple of it)


def _kind(hint):
  """('prim', dtype) | ('array', subtype, length) | ('struct', cls) of one field's type hint."""
  if typing.get_origin(hint) is typing.Annotated:
    base, *meta = typing.get_args(hint)
    for m in meta:
      if isinstance(m, str) and m in PRIMITIVES:
        return ("prim", np.dtype("<" + PRIMITIVES[m]))
      if isinstance(m, _idl_array):
        return ("array", m.subtype, int(m.length))
    raise TypeError(f"unsupported IDL type {hint!r} (fixed-size primitives, arrays and structs only)")
  if hint in _PLAIN:
    return ("prim", np.dtype(_PLAIN[hint]))
  if isinstance(hint, type) and dataclasses.is_dataclass(hint):
    return ("struct", hint)
  raise TypeError(f"unsupported IDL type {hint!r}")


def _hints(cls) -> dict:
  return typing.get_type_hints(cls, include_extras=True)


def _fields(cls) -> list[tuple[str, object]]:
  hints = _hints(cls)
  return [(f.name, hints[f.name]) for f in dataclasses.fields(cls)]


def _alignment(hint, rule: str) -> int:
  k = _kind(hint)
  if k[0] == "prim":
    return min(k[1].itemsize, 8)
  if k[0] == "array":
    return _alignment(k[1], rule)
  return max(_alignment(h, rule) for _, h in _fields(k[1])) if rule == "c" else 1


class Layout:
  """Leaf offsets of a fixed-size IDL struct under the 'cdr' or 'c' rule (see the module docstring)."""

  def __init__(self, cls, rule: str = "cdr"):
    if rule not in ("cdr", "c"):
      raise ValueError(f"rule must be 'cdr' or 'c', got {rule!r}")
    self.cls, self.rule = cls, rule
    self.leaves: dict[str, Leaf] = {}
    self._acc: dict[str, list] = {}
    self.size = self._walk(cls, "", 0, ())
    for path, (dt, offs, dims) in self._acc.items():
      o = np.asarray(offs, np.intp).reshape(dims)
      assert not (o % dt.itemsize).any(), (path, o)  # both rules align every primitive to its size
      self.leaves[path] = Leaf(dt, o, o // dt.itemsize)
    del self._acc

  def _walk(self, hint, path: str, pos: int, dims: tuple[int, ...]) -> int:
    """Lay out one value of type ``hint`` at ``pos``; returns the position after it."""
    k = _kind(hint)
    if k[0] == "prim":
      a = min(k[1].itemsize, 8)
      pos = (pos + a - 1) // a * a
      e = self._acc.setdefault(path, [k[1], [], dims])
      e[1].append(pos)
      return pos + k[1].itemsize
    if k[0] == "array":
      sub, n = k[1], k[2]
      for _ in range(n):  # each leaf below gains a dimension of n
        pos = self._walk(sub, path, pos, dims + (n,))
      return pos
    cls = k[1]
    if self.rule == "c":
      a = _alignment(hint, "c")
      pos = (pos + a - 1) // a * a
    start = pos
    for name, h in _fields(cls):
      pos = self._walk(h, f"{path}.{name}" if path else name, pos, dims)
    if self.rule == "c":
      a = _alignment(hint, "c")
      pos = start + ((pos - start) + a - 1) // a * a
    return pos

  def __repr__(self) -> str:
    return f"Layout({self.cls.__name__}, {self.rule!r}, {self.size} bytes, {len(self.leaves)} leaves)"

  # ------------------------------------------------------------------ numpy access
  @staticmethod
  def _view(buf: np.ndarray, leaf: Leaf) -> np.ndarray:
    size = leaf.dtype.itemsize
    return buf[:buf.size // size * size].view(leaf.dtype)

  def views(self, buf: np.ndarray) -> dict:
    """Typed views of ``buf``, one per leaf dtype (pass to :meth:`get` / :meth:`set` for many leaves)."""
    return {leaf.dtype: self._view(buf, leaf) for leaf in self.leaves.values()}

  def get(self, buf: np.ndarray, path: str, views: dict | None = None) -> np.ndarray:
    """Values of leaf ``path`` in the body ``buf`` (uint8 array), shaped as its offsets."""
    leaf = self.leaves[path]
    return (views[leaf.dtype] if views is not None else self._view(buf, leaf))[leaf.index]

  def set(self, buf: np.ndarray, path: str, values, views: dict | None = None) -> None:
    """Write leaf ``path`` into ``buf`` (a scalar or an array of its shape, cast to its dtype)."""
    leaf = self.leaves[path]
    (views[leaf.dtype] if views is not None else self._view(buf, leaf))[leaf.index] = values

  def empty(self) -> np.ndarray:
    return np.zeros(self.size, np.uint8)


def byte_map(src: Layout, dst: Layout) -> np.ndarray:
  """For each byte of a ``dst`` image, the index of the same byte in a ``src`` image of the same struct, or
  ``src.size`` for padding (gather from the source with one zero byte appended). [dst.size] intp"""
  if src.cls is not dst.cls:
    raise ValueError("byte_map needs two layouts of the same struct")
  out = np.full(dst.size, src.size, np.intp)
  for path, d in dst.leaves.items():
    s = src.leaves[path]
    k = np.arange(d.dtype.itemsize)
    out[(d.offsets.reshape(-1, 1) + k).reshape(-1)] = (s.offsets.reshape(-1, 1) + k).reshape(-1)
  return out


class Transcoder:
  """Copies a struct between two layouts with one gather (see :func:`byte_map`)."""

  def __init__(self, src: Layout, dst: Layout):
    self.src, self.dst = src, dst
    self.map = byte_map(src, dst)
    self._ext = np.zeros(src.size + 1, np.uint8)

  def __call__(self, src_image: np.ndarray) -> np.ndarray:
    if src_image.size < self.src.size:
      raise ValueError(f"{self.src.cls.__name__} needs {self.src.size} bytes, got {src_image.size}")
    self._ext[:self.src.size] = src_image[:self.src.size]
    return self._ext[self.map]
