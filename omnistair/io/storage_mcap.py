"""A ROS 2 mcap file, walked record by record from its magic (no summary section or index needed).

Damage: a file cut short is read up to the cut (``truncated``); a chunk that does not decompress or parse
(failed decompression, size or CRC mismatch) is skipped, keeping the records before a bad record in it;
a record of impossible length or kind makes the reader look for the next record that parses (a chunk, or a
message of a known channel) and go on. Each chunk's messages come sorted by log time.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from pathlib import Path

from omnistair.io.cdr import CdrReader
from omnistair.io.storage_base import DECODE_ERRORS, MappedFile, TopicInfo, count_damage, decompress, normalize_msgtype

MCAP_MAGIC = b"\x89MCAP0\r\n"
_U16 = struct.Struct("<H")
_U64 = struct.Struct("<Q")
_MCAP_OPS = set(range(0x01, 0x11))


class McapStorage(MappedFile):
  """A ROS 2 mcap file, walked record by record (the summary section is not needed)."""

  kind = "ros2-mcap"
  magic = MCAP_MAGIC
  what = "an mcap bag"
  not_magic = "not an mcap file (no mcap magic)"

  def __init__(self, path: Path, stats: dict, message_compression: bool = False):
    super().__init__(path, stats)
    self._zstd = message_compression
    self.schemas: dict[int, tuple[str, str]] = {}  # id -> (name, definition)
    self.channels: dict[int, tuple[str, int, str]] = {}  # id -> (topic, schema id, encoding)
    self._counts: dict[int, int] = {}
    for _ in self._walk(meta=True):
      pass
    self.topics = {}
    for cid, (topic, sid, enc) in self.channels.items():
      name, msgdef = self.schemas.get(sid, ("", ""))
      self.topics[topic] = TopicInfo(topic, normalize_msgtype(name), enc, msgdef, self._counts.get(cid, 0))

  def counts(self) -> dict[str, int]:
    return {t.topic: t.count or 0 for t in self.topics.values()}

  def _record(self, buf, pos: int, end: int, meta: bool, messages: list, chunk: bool) -> None:
    """Parse the record at pos (its length already checked); schemas and channels are kept, messages of
    known channels appended as (log time, channel id, data)."""
    op = buf[pos]
    c = CdrReader(buf, pos + 9, end, aligned=False)
    if op == 0x03:
      sid, name, _enc = c.u16(), _string(c), _string(c)
      self.schemas[sid] = (name, bytes(c.sized()).decode(errors="replace"))
    elif op == 0x04:
      cid, sid, topic, enc = c.u16(), c.u16(), _string(c), _string(c)
      self.channels.setdefault(cid, (topic, sid, enc))
    elif op == 0x05:
      cid, _seq, t = c.u16(), c.u32(), c.u64()
      c.u64()
      if meta:
        self._counts[cid] = self._counts.get(cid, 0) + 1
      else:
        messages.append((t, cid, bytes(buf[c.pos:end])))
    elif op == 0x06 and not chunk:
      c.u64(), c.u64()
      size, crc, comp = c.u64(), c.u32(), _string(c)
      n = c.u64()
      data = decompress(c.take(n), comp, size)
      if crc:
        import zlib

        if zlib.crc32(data) != crc:
          raise ValueError("chunk CRC mismatch")
      p = 0
      try:
        while p < len(data):
          if p + 9 > len(data):
            raise IndexError("chunk ends inside a record header")
          length = _U64.unpack_from(data, p + 1)[0]
          if data[p] not in (0x03, 0x04, 0x05) or p + 9 + length > len(data):
            raise ValueError(f"record of kind {data[p]:#x} and length {length} inside a chunk")
          self._record(data, p, p + 9 + length, meta, messages, True)
          p += 9 + length
      except DECODE_ERRORS as e:  # keep what came before the bad record
        if not meta:
          count_damage(self.stats, f"{self.path.name} chunk at byte {pos}", e)

  def _valid_chunk(self, p: int, size: int) -> bool:
    mm = self._mm
    if p + 9 + 40 > size or mm[p] != 0x06:
      return False
    length = _U64.unpack_from(mm, p + 1)[0]
    if length < 40 or p + 9 + length > size:
      return False
    c = CdrReader(mm, p + 9, p + 9 + length, aligned=False)
    try:
      t0, t1, _size, _crc, n = c.u64(), c.u64(), c.u64(), c.u32(), c.u32()
      if t0 > t1 or n > 4 or bytes(c.take(n)) not in (b"", b"lz4", b"zstd"):
        return False
      return c.u64() == length - 40 - n  # the records' size: what is left of the chunk
    except ValueError:
      return False

  def _valid_message(self, p: int, size: int) -> bool:
    mm = self._mm
    if p + 9 + 22 > size or mm[p] != 0x05:
      return False
    length = _U64.unpack_from(mm, p + 1)[0]
    if length < 22 or p + 9 + length > size or _U16.unpack_from(mm, p + 9)[0] not in self.channels:
      return False
    q = p + 9 + length
    return q == size or (q + 9 <= size and self._mm[q] in _MCAP_OPS)

  def _resync(self, pos: int, size: int) -> int | None:
    """Offset of the next record after pos that parses as a chunk or a message of a known channel."""
    mm, p = self._mm, pos + 1
    while p < size:
      a, b = mm.find(b"\x06", p), mm.find(b"\x05", p)
      cands = [x for x in (a, b) if x >= 0]
      if not cands:
        return None
      q = min(cands)
      if (mm[q] == 0x06 and self._valid_chunk(q, size)) or (mm[q] == 0x05 and self._valid_message(q, size)):
        return q
      p = q + 1
    return None

  def _walk(self, meta: bool) -> Iterator[tuple[int, int, bytes]]:
    """(log time, channel id, data) of every readable message, chunk by chunk (``meta``: only collect
    schemas, channels and counts)."""
    mm, size = self._mm, len(self._mm)
    pos = 8
    while pos < size:
      if pos + 9 > size:
        self._truncated(pos, meta)
        return
      op, length = mm[pos], _U64.unpack_from(mm, pos + 1)[0]
      if op in (0x02, 0x0F):  # footer or data end: the data section is over
        return
      if op not in _MCAP_OPS and op < 0x80:
        if not meta:
          count_damage(self.stats, f"{self.path.name} byte {pos}", f"no mcap record (kind {op:#x}); skipped ahead")
        nxt = self._resync(pos, size)
        if nxt is None:
          return
        pos = nxt
        continue
      if pos + 9 + length > size:  # a record cut by the end of the file, or a damaged length
        nxt = self._resync(pos, size)
        if nxt is None:
          self._truncated(pos, meta)
          return
        if not meta:
          count_damage(self.stats, f"{self.path.name} byte {pos}", f"record length {length} runs past the end of the "
                 "file; skipped ahead")
        pos = nxt
        continue
      messages: list = []
      try:
        self._record(mm, pos, pos + 9 + length, meta, messages, False)
      except DECODE_ERRORS as e:
        if not meta:
          count_damage(self.stats, f"{self.path.name} record at byte {pos}", e)
      messages.sort(key=lambda m: m[0])
      yield from messages
      pos += 9 + length

  def _truncated(self, pos: int, meta: bool) -> None:
    if not meta:
      self.stats["truncated"] = True
      count_damage(self.stats, self.path.name, f"file ends inside a record at byte {pos} (cut short?)")

  def messages(self, topics) -> Iterator[tuple[str, int, bytes]]:
    want = {cid for cid, (topic, _, _) in self.channels.items() if topic in set(topics)}
    for t, cid, data in self._walk(meta=False):
      if cid not in want:
        continue
      if self._zstd:  # the bag's metadata.yaml says: zstd per message
        try:
          data = decompress(data, "zstd")
        except DECODE_ERRORS as e:
          count_damage(self.stats, f"{self.path.name} message at {t} ns", e)
          continue
      yield self.channels[cid][0], t, data


def _string(c: CdrReader) -> str:
  """An mcap string: a uint32 length, then UTF-8 bytes (no NUL)."""
  return bytes(c.sized()).decode()
