"""A ROS 1 bag (format 2.0), walked record by record from its magic (the index at its end is not needed).

A record is a header (a uint32 length, then ``name=value`` fields, each after its own uint32 length) and
data (a uint32 length, then the bytes); a chunk's data holds connection and message records. Damage: a
file cut short is read up to the cut (``truncated``); a chunk that does not decompress or parse is skipped,
keeping the records before a bad record in it; a record that does not parse makes the reader look for the
next one whose header holds a known ``op`` field. Each chunk's messages come sorted by time.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from pathlib import Path

from omnistair.io.storage_base import DECODE_ERRORS, MappedFile, TopicInfo, count_damage, decompress, normalize_msgtype

ROS1_MAGIC = b"#ROSBAG V2.0\n"
_U32 = struct.Struct("<I")


def _ros1_fields(buf, p: int, stop: int) -> dict[str, bytes]:
  """The ``name=value`` fields (each after its uint32 length) of buf[p:stop]."""
  fields = {}
  while p < stop:
    k = _U32.unpack_from(buf, p)[0]
    if p + 4 + k > stop:
      raise ValueError("header field runs past the header")
    name, sep, value = bytes(buf[p + 4:p + 4 + k]).partition(b"=")
    if not sep:
      raise ValueError("header field without '='")
    fields[name.decode()] = value
    p += 4 + k
  return fields


def _ros1_header(buf, pos: int, end: int) -> tuple[dict[str, bytes], int]:
  """(fields, end of the header) of the ROS 1 record header at pos (a uint32 length, then the fields)."""
  n = _U32.unpack_from(buf, pos)[0]
  if n > 1 << 20 or pos + 4 + n > end:
    raise ValueError(f"record header of {n} bytes runs past the data")
  return _ros1_fields(buf, pos + 4, pos + 4 + n), pos + 4 + n


class Ros1Storage(MappedFile):
  """A ROS 1 bag (format 2.0), walked record by record (the index at its end is not needed)."""

  kind = "ros1"
  magic = ROS1_MAGIC
  what = "a ROS 1 bag"
  not_magic = "not a ROS 1 bag (version 2.0)"

  def __init__(self, path: Path, stats: dict):
    super().__init__(path, stats)
    self.conns: dict[int, tuple[str, str, str]] = {}  # id -> (topic, type, definition)
    self._counts: dict[int, int] = {}
    for _ in self._walk(meta=True):
      pass
    self.topics = {}
    for cid, (topic, t, d) in self.conns.items():
      prev = self.topics.get(topic)
      n = self._counts.get(cid, 0) + (prev.count if prev else 0)
      self.topics[topic] = TopicInfo(topic, normalize_msgtype(t), "ros1", d, n)

  def counts(self) -> dict[str, int]:
    return {t.topic: t.count or 0 for t in self.topics.values()}

  @staticmethod
  def _parse(buf, pos: int, end: int) -> tuple[int, dict, int, int]:
    """(op, header fields, data start, next record) of the record at pos."""
    fields, p = _ros1_header(buf, pos, end)
    if p + 4 > end:
      raise ValueError("record ends before its data length")
    n = _U32.unpack_from(buf, p)[0]
    if p + 4 + n > end:
      raise ValueError(f"record data of {n} bytes runs past the data")
    return fields["op"][0], fields, p + 4, p + 4 + n

  def _one(self, op: int, fields: dict, buf, a: int, b: int, meta: bool, out: list) -> None:
    if op == 0x07:
      cid = _U32.unpack(fields["conn"])[0]
      info = _ros1_fields(buf, a, b)  # the data of a connection record is header fields too
      self.conns.setdefault(cid, (fields["topic"].decode(), info["type"].decode(),
                                  info.get("message_definition", b"").decode(errors="replace")))
    elif op == 0x02:
      cid = _U32.unpack(fields["conn"])[0]
      sec, nsec = struct.unpack("<II", fields["time"])
      if meta:
        self._counts[cid] = self._counts.get(cid, 0) + 1
      else:
        out.append((sec * 1_000_000_000 + nsec, cid, bytes(buf[a:b])))

  def _chunk(self, fields: dict, buf, a: int, b: int, meta: bool, out: list, where: str) -> None:
    data = decompress(buf[a:b], fields["compression"].decode(), _U32.unpack(fields["size"])[0])
    p = 0
    while p < len(data):
      try:
        op, f, x, y = self._parse(data, p, len(data))
        self._one(op, f, data, x, y, meta, out)
      except DECODE_ERRORS as e:  # keep what came before the bad record
        if not meta:
          count_damage(self.stats, where, e)
        return
      p = y

  def _resync(self, pos: int, size: int) -> int | None:
    """Start of the next record after pos whose header parses and holds the op field found."""
    mm, p = self._mm, pos + 1
    while p < size:
      hits = [x for x in (mm.find(b"op=\x05", p), mm.find(b"op=\x02", p), mm.find(b"op=\x07", p)) if x >= 0]
      if not hits:
        return None
      o = min(hits)
      for start in range(o - 8, max(pos, o - 8 - 512), -1):
        try:
          self._parse(mm, start, size)
          fields, q = _ros1_header(mm, start, size)
          if q > o:
            return start
        except DECODE_ERRORS:
          continue
      p = o + 1
    return None

  def _walk(self, meta: bool) -> Iterator[tuple[int, int, bytes]]:
    """(time ns, connection id, data) of every readable message, chunk by chunk (``meta``: only collect
    connections and counts)."""
    mm, size = self._mm, len(self._mm)
    pos = len(ROS1_MAGIC)
    while pos < size:
      try:
        op, fields, a, b = self._parse(mm, pos, size)
      except DECODE_ERRORS:
        nxt = self._resync(pos, size)
        if not meta:
          if nxt is None:
            self.stats["truncated"] = True
            count_damage(self.stats, self.path.name, f"no readable record after byte {pos} (cut short?)")
          else:
            count_damage(self.stats, f"{self.path.name} byte {pos}", "record does not parse; skipped ahead")
        if nxt is None:
          return
        pos = nxt
        continue
      out: list = []
      try:
        if op == 0x05:
          self._chunk(fields, mm, a, b, meta, out, f"{self.path.name} chunk at byte {pos}")
        else:
          self._one(op, fields, mm, a, b, meta, out)
      except DECODE_ERRORS as e:
        if not meta:
          count_damage(self.stats, f"{self.path.name} record at byte {pos}", e)
      out.sort(key=lambda m: m[0])
      yield from out
      pos = b

  def messages(self, topics) -> Iterator[tuple[str, int, bytes]]:
    want = {cid for cid, (topic, _, _) in self.conns.items() if topic in set(topics)}
    for t, cid, data in self._walk(meta=False):
      if cid in want:
        yield self.conns[cid][0], t, data
