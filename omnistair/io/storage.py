"""The raw messages of a recorded bag, whatever its storage, read as far as the file is readable.

Storages: a ROS 2 bag folder (``metadata.yaml`` and its ``.db3`` / ``.mcap`` files; a folder whose
``metadata.yaml`` was never written, as when ``ros2 bag record`` is killed, is read from its storage
files), a bare ``.db3`` (sqlite3) or ``.mcap`` file, and a ROS 1 bag (``.bag``, format 2.0). The kind
of a file is told by its first bytes, not its name.

Every reader walks the file itself (no index or summary needed) and keeps going past damage, counting
it in ``stats`` (``storage_errors``: regions that could not be read; ``storage_error``: what the last
one was):

=====================================  ==========================================================
sqlite3 page that is malformed         the rows it holds are skipped (row ranges that fail are
                                       halved down to single rows); a row whose data cannot be
                                       read is skipped
mcap / ROS 1 file cut short            everything before the cut is read (``truncated``)
mcap / ROS 1 chunk that does not       the chunk is skipped (failed decompression, size or CRC
decompress or parse                    mismatch); the records before a bad record in it are kept
mcap / ROS 1 record of impossible      the reader looks for the next record that parses
length or kind                         (a chunk, or a message of a known channel) and goes on
=====================================  ==========================================================

Messages come in recording order: sqlite3 rows by timestamp, mcap and ROS 1 messages in file order
with each chunk's messages sorted by time.
"""

from __future__ import annotations

import bz2
import mmap
import sqlite3
import struct
import tempfile
import urllib.parse
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from omnistair.errors import InputFileError

MCAP_MAGIC = b"\x89MCAP0\r\n"
ROS1_MAGIC = b"#ROSBAG V2.0\n"
SQLITE_MAGIC = b"SQLite format 3\x00"

_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_DECODE_ERRORS = (ValueError, struct.error, IndexError, KeyError, UnicodeDecodeError, OSError, EOFError,
                  MemoryError, OverflowError, RuntimeError)
"""What decompressing or parsing damaged bytes raises (lz4, zstd and bz2 raise their own RuntimeError /
OSError / ValueError subclasses)."""


class BagError(InputFileError):
  """A path given as a bag is not one, cannot be read at all, or lacks what was asked for; the message
  names the file."""


@dataclass(frozen=True)
class TopicInfo:
  """One topic of a bag."""

  topic: str
  msgtype: str
  """ROS 2 spelling, ``pkg/msg/Name`` (a ROS 1 bag's ``pkg/Name`` is normalized)."""
  encoding: str
  """'cdr' (ROS 2) or 'ros1'."""
  msgdef: str = ""
  """The message definition the bag carries for the type ('' when none)."""
  count: int | None = None
  """Messages on the topic by the bag's own account (None when it does not say)."""


def normalize_msgtype(name: str) -> str:
  """``pkg/Name`` -> ``pkg/msg/Name`` (ROS 1 spelling to ROS 2); ROS 2 names are kept."""
  parts = name.split("/")
  return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else name


def _error(stats: dict, where: str, e: BaseException | str) -> None:
  stats["storage_errors"] = stats.get("storage_errors", 0) + 1
  stats["storage_error"] = f"{where}: {e if isinstance(e, str) else f'{type(e).__name__}: {e}'}"


def _decompress(data: bytes, compression: str, size: int | None = None) -> bytes:
  if compression in ("", "none"):
    out = bytes(data)
  elif compression == "lz4":
    import lz4.frame

    out = lz4.frame.decompress(data)
  elif compression == "zstd":
    from backports import zstd

    out = zstd.decompress(data)
  elif compression == "bz2":
    out = bz2.decompress(data)
  else:
    raise ValueError(f"unsupported compression {compression!r}")
  if size is not None and len(out) != size:
    raise ValueError(f"decompressed {len(out)} bytes, the record says {size}")
  return out


# --------------------------------------------------------------------------------------------- sqlite3
class SqliteStorage:
  """A ROS 2 sqlite3 storage file (``.db3``), read row range by row range."""

  kind = "ros2-sqlite3"
  CHUNK_IDS = 4096

  def __init__(self, path: Path, stats: dict, message_compression: bool = False):
    self.path, self.stats, self._zstd = path, stats, message_compression
    uri = f"file:{urllib.parse.quote(str(path.resolve()))}?mode=ro&immutable=1"
    try:
      self._con = sqlite3.connect(uri, uri=True)
      rows = self._con.execute("SELECT id, name, type, serialization_format FROM topics").fetchall()
    except sqlite3.DatabaseError as e:
      raise BagError(f"{path}: not a readable ROS 2 sqlite3 bag ({type(e).__name__}: {e})") from e
    defs = {}
    try:
      defs = {t: d for t, d in self._con.execute(
        "SELECT topic_type, encoded_message_definition FROM message_definitions").fetchall()}
    except sqlite3.DatabaseError:  # schema < 4 has no such table; a damaged one only loses definitions
      pass
    self._ids = {name: int(i) for i, name, _, _ in rows}
    self.topics = {name: TopicInfo(name, normalize_msgtype(t), "cdr" if fmt == "cdr" else str(fmt), defs.get(t, ""))
                   for _, name, t, fmt in rows}
    self._index: list[tuple[int, int, int]] | None = None

  def _range(self, a: int, b: int, out: list) -> tuple[bool, bool]:
    """Rows with ids in [a, b) into out, halving ranges that fail; (any row read, any range failed)."""
    stack, got, failed = [(a, b)], False, False
    while stack:
      lo, hi = stack.pop()
      try:  # one row by key: a range scan steps onto the next page to see where it ends
        rows = self._con.execute("SELECT id, topic_id, timestamp FROM messages WHERE id = ?", (lo,)).fetchall() \
          if hi - lo == 1 else self._con.execute("SELECT id, topic_id, timestamp FROM messages WHERE id >= ? AND "
                                                 "id < ?", (lo, hi)).fetchall()
      except sqlite3.DatabaseError as e:
        failed = True
        if hi - lo <= 1:
          _error(self.stats, f"{self.path.name} message row {lo}", e)
        else:
          mid = (lo + hi) // 2
          stack += [(mid, hi), (lo, mid)]
        continue
      out.extend(rows)
      got = got or bool(rows)
    return got, failed

  def _rows(self) -> list[tuple[int, int, int]]:
    """(timestamp, id, topic id) of every readable row, in recording order."""
    if self._index is not None:
      return self._index
    out: list = []
    try:
      lo, hi = self._con.execute("SELECT min(id), max(id) FROM messages").fetchone()
      known = True
    except sqlite3.DatabaseError as e:  # the b-tree edge is damaged: walk up from id 1 until the rows end
      _error(self.stats, f"{self.path.name} messages", e)
      lo, hi, known = 1, None, False
    if lo is None:
      lo, hi, known = 1, 0, True
    a, dead = int(lo), 0
    while (a <= hi) if known else dead < 16:
      b = a + self.CHUNK_IDS if not known else min(a + self.CHUNK_IDS, hi + 1)
      got, failed = self._range(a, b, out)
      if not known:
        if not got and not failed:
          break
        dead = dead + 1 if not got else 0
      a = b
    self._index = sorted((int(t), int(i), int(tid)) for i, tid, t in out)
    return self._index

  def counts(self) -> dict[str, int]:
    by_id = {}
    for _, _, tid in self._rows():
      by_id[tid] = by_id.get(tid, 0) + 1
    return {name: by_id.get(i, 0) for name, i in self._ids.items()}

  def messages(self, topics) -> Iterator[tuple[str, int, bytes]]:
    names = {i: n for n, i in self._ids.items() if n in set(topics)}
    for t, i, tid in self._rows():
      if tid not in names:
        continue
      try:
        row = self._con.execute("SELECT data FROM messages WHERE id = ?", (i,)).fetchone()
        data = bytes(row[0])
        if self._zstd:
          data = _decompress(data, "zstd")
      except (sqlite3.DatabaseError, TypeError, *_DECODE_ERRORS) as e:
        _error(self.stats, f"{self.path.name} message row {i}", e)
        continue
      yield names[tid], t, data

  def close(self) -> None:
    self._con.close()


# ------------------------------------------------------------------------------------------------ mcap
class _Cursor:
  """Reads little-endian fields of one record's bytes; running past its end raises IndexError."""

  __slots__ = ("buf", "pos", "end")

  def __init__(self, buf, pos: int = 0, end: int | None = None):
    self.buf, self.pos, self.end = buf, pos, len(buf) if end is None else end

  def take(self, n: int):
    if n < 0 or self.pos + n > self.end:
      raise IndexError(f"record field of {n} bytes runs past the record's end")
    p = self.pos
    self.pos += n
    return self.buf[p:p + n]

  def u16(self) -> int:
    return _U16.unpack(self.take(2))[0]

  def u32(self) -> int:
    return _U32.unpack(self.take(4))[0]

  def u64(self) -> int:
    return _U64.unpack(self.take(8))[0]

  def string(self) -> str:
    return bytes(self.take(self.u32())).decode()


_MCAP_OPS = set(range(0x01, 0x11))


class McapStorage:
  """A ROS 2 mcap file, walked record by record (the summary section is not needed)."""

  kind = "ros2-mcap"

  def __init__(self, path: Path, stats: dict, message_compression: bool = False):
    self.path, self.stats, self._zstd = path, stats, message_compression
    self._file = path.open("rb")
    try:
      self._mm = mmap.mmap(self._file.fileno(), 0, access=mmap.ACCESS_READ)
    except ValueError as e:  # an empty file
      self._file.close()
      raise BagError(f"{path}: empty file, not an mcap bag") from e
    if self._mm[:8] != MCAP_MAGIC:
      self.close()
      raise BagError(f"{path}: not an mcap file (no mcap magic)")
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
    c = _Cursor(buf, pos + 9, end)
    if op == 0x03:
      sid, name, _enc = c.u16(), c.string(), c.string()
      self.schemas[sid] = (name, bytes(c.take(c.u32())).decode(errors="replace"))
    elif op == 0x04:
      cid, sid, topic, enc = c.u16(), c.u16(), c.string(), c.string()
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
      size, crc, comp = c.u64(), c.u32(), c.string()
      n = c.u64()
      data = _decompress(c.take(n), comp, size)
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
      except _DECODE_ERRORS as e:  # keep what came before the bad record
        if not meta:
          _error(self.stats, f"{self.path.name} chunk at byte {pos}", e)

  def _valid_chunk(self, p: int, size: int) -> bool:
    mm = self._mm
    if p + 9 + 40 > size or mm[p] != 0x06:
      return False
    length = _U64.unpack_from(mm, p + 1)[0]
    if length < 40 or p + 9 + length > size:
      return False
    t0, t1 = struct.unpack_from("<QQ", mm, p + 9)
    n = _U32.unpack_from(mm, p + 9 + 28)[0]
    if t0 > t1 or n > 4:
      return False
    comp = bytes(mm[p + 9 + 32:p + 9 + 32 + n])
    if comp not in (b"", b"lz4", b"zstd"):
      return False
    return _U64.unpack_from(mm, p + 9 + 32 + n)[0] == length - 40 - n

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
          _error(self.stats, f"{self.path.name} byte {pos}", f"no mcap record (kind {op:#x}); skipped ahead")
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
          _error(self.stats, f"{self.path.name} byte {pos}", f"record length {length} runs past the end of the "
                 "file; skipped ahead")
        pos = nxt
        continue
      messages: list = []
      try:
        self._record(mm, pos, pos + 9 + length, meta, messages, False)
      except _DECODE_ERRORS as e:
        if not meta:
          _error(self.stats, f"{self.path.name} record at byte {pos}", e)
      messages.sort(key=lambda m: m[0])
      yield from messages
      pos += 9 + length

  def _truncated(self, pos: int, meta: bool) -> None:
    if not meta:
      self.stats["truncated"] = True
      _error(self.stats, self.path.name, f"file ends inside a record at byte {pos} (cut short?)")

  def messages(self, topics) -> Iterator[tuple[str, int, bytes]]:
    want = {cid for cid, (topic, _, _) in self.channels.items() if topic in set(topics)}
    for t, cid, data in self._walk(meta=False):
      if cid not in want:
        continue
      if self._zstd:  # the bag's metadata.yaml says: zstd per message
        try:
          data = _decompress(data, "zstd")
        except _DECODE_ERRORS as e:
          _error(self.stats, f"{self.path.name} message at {t} ns", e)
          continue
      yield self.channels[cid][0], t, data

  def close(self) -> None:
    mm = getattr(self, "_mm", None)
    if mm is not None:
      mm.close()
    self._file.close()


# ----------------------------------------------------------------------------------------------- ROS 1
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


class Ros1Storage:
  """A ROS 1 bag (format 2.0), walked record by record (the index at its end is not needed)."""

  kind = "ros1"

  def __init__(self, path: Path, stats: dict):
    self.path, self.stats = path, stats
    self._file = path.open("rb")
    try:
      self._mm = mmap.mmap(self._file.fileno(), 0, access=mmap.ACCESS_READ)
    except ValueError as e:
      self._file.close()
      raise BagError(f"{path}: empty file, not a ROS 1 bag") from e
    if self._mm[:len(ROS1_MAGIC)] != ROS1_MAGIC:
      self.close()
      raise BagError(f"{path}: not a ROS 1 bag (version 2.0)")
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
    data = _decompress(buf[a:b], fields["compression"].decode(), _U32.unpack(fields["size"])[0])
    p = 0
    while p < len(data):
      try:
        op, f, x, y = self._parse(data, p, len(data))
        self._one(op, f, data, x, y, meta, out)
      except _DECODE_ERRORS as e:  # keep what came before the bad record
        if not meta:
          _error(self.stats, where, e)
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
        except _DECODE_ERRORS:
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
      except _DECODE_ERRORS:
        nxt = self._resync(pos, size)
        if not meta:
          if nxt is None:
            self.stats["truncated"] = True
            _error(self.stats, self.path.name, f"no readable record after byte {pos} (cut short?)")
          else:
            _error(self.stats, f"{self.path.name} byte {pos}", "record does not parse; skipped ahead")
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
      except _DECODE_ERRORS as e:
        if not meta:
          _error(self.stats, f"{self.path.name} record at byte {pos}", e)
      out.sort(key=lambda m: m[0])
      yield from out
      pos = b

  def messages(self, topics) -> Iterator[tuple[str, int, bytes]]:
    want = {cid for cid, (topic, _, _) in self.conns.items() if topic in set(topics)}
    for t, cid, data in self._walk(meta=False):
      if cid in want:
        yield self.conns[cid][0], t, data

  def close(self) -> None:
    mm = getattr(self, "_mm", None)
    if mm is not None:
      mm.close()
    self._file.close()


# ------------------------------------------------------------------------------------------- any bag
class Bag:
  """An opened bag: its topics (:class:`TopicInfo` by name) and :meth:`messages` across its files."""

  def __init__(self, path: Path, parts: list, stats: dict, tmp: tempfile.TemporaryDirectory | None = None):
    self.path, self.parts, self.stats, self._tmp = path, parts, stats, tmp
    self.topics: dict[str, TopicInfo] = {}
    for part in parts:
      for name, info in part.topics.items():
        prev = self.topics.get(name)
        if prev is None:
          self.topics[name] = info
        elif prev.count is not None and info.count is not None:
          self.topics[name] = TopicInfo(name, prev.msgtype, prev.encoding, prev.msgdef or info.msgdef,
                                        prev.count + info.count)

  @property
  def kind(self) -> str:
    return self.parts[0].kind if self.parts else "empty"

  def count(self, topic: str) -> int:
    """Readable messages on ``topic`` (sqlite3: rows whose index part reads; mcap / ROS 1: records found)."""
    return sum(p.counts().get(topic, 0) for p in self.parts)

  def messages(self, topics) -> Iterator[tuple[str, int, bytes]]:
    """(topic, receive time ns, raw bytes) of every readable message on ``topics``."""
    for part in self.parts:
      yield from part.messages(topics)

  def close(self) -> None:
    for part in self.parts:
      part.close()
    if self._tmp is not None:
      self._tmp.cleanup()

  def __enter__(self) -> "Bag":
    return self

  def __exit__(self, *exc) -> None:
    self.close()


def _magic(path: Path) -> bytes:
  with path.open("rb") as f:
    return f.read(16)


def _open_file(path: Path, stats: dict, message_compression: bool = False):
  head = _magic(path)
  if head.startswith(SQLITE_MAGIC):
    return SqliteStorage(path, stats, message_compression)
  if head.startswith(MCAP_MAGIC):
    return McapStorage(path, stats, message_compression)
  if head.startswith(ROS1_MAGIC[:9]):
    if not head.startswith(ROS1_MAGIC[:12]):
      raise BagError(f"{path}: a ROS 1 bag of format {head[9:12].decode(errors='replace')}; only 2.0 is read")
    return Ros1Storage(path, stats)
  if not head:
    raise BagError(f"{path}: empty file, not a bag")
  raise BagError(f"{path}: not a readable ROS 2 bag file or ROS 1 bag (its first bytes are neither sqlite3, "
                 "mcap nor '#ROSBAG')")


def _folder_files(path: Path, stats: dict) -> tuple[list[Path], bool, tempfile.TemporaryDirectory | None]:
  """(storage files, per-message zstd compression, temporary folder) of a ROS 2 bag folder."""
  meta = path / "metadata.yaml"
  files = sorted(p for p in path.iterdir() if p.suffix in (".db3", ".mcap") or p.name.endswith(".zstd"))
  if not meta.exists():
    if not files:
      raise BagError(f"{path}: not a ROS 2 bag folder (it has no metadata.yaml and no .db3 or .mcap file)")
    stats["metadata"] = "missing: read from the storage files"
    return [p for p in files if p.suffix in (".db3", ".mcap")], False, None
  import yaml

  try:
    info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
    names = [Path(p).name for p in info["relative_file_paths"]]
    mode = str(info.get("compression_mode", "") or "").lower()
  except (yaml.YAMLError, KeyError, TypeError, UnicodeDecodeError) as e:
    if not files:
      raise BagError(f"{meta}: malformed metadata.yaml ({type(e).__name__}) and no .db3 or .mcap file") from e
    stats["metadata"] = f"unreadable ({type(e).__name__}): read from the storage files"
    return [p for p in files if p.suffix in (".db3", ".mcap")], False, None
  found = [path / n for n in names if (path / n).exists()]
  missing = [n for n in names if not (path / n).exists()]
  if missing:
    _error(stats, str(path), f"storage files listed in metadata.yaml are missing: {missing}")
  if not found:
    raise BagError(f"{path}: none of the storage files metadata.yaml lists is there ({missing})")
  tmp = None
  if mode == "file":
    from backports import zstd

    tmp = tempfile.TemporaryDirectory(prefix="omnistair-bag-")
    plain = []
    for p in found:
      out = Path(tmp.name) / p.name.removesuffix(".zstd")
      try:
        with p.open("rb") as src, zstd.open(src, "rb") as z, out.open("wb") as dst:
          while block := z.read(1 << 20):
            dst.write(block)
      except _DECODE_ERRORS as e:  # what decompressed before the damage is kept
        _error(stats, p.name, e)
      plain.append(out)
    found = plain
  return found, mode == "message", tmp


def open_storage(path: str | Path, stats: dict | None = None) -> Bag:
  """The bag at ``path`` (ROS 2 folder, ``.db3``, ``.mcap`` or ROS 1 ``.bag``), opened for reading.

  Raises FileNotFoundError (with its filename) when nothing is there and :class:`BagError` when what is
  there is no bag or none of it is readable. Damage found later is counted in ``stats``.
  """
  import errno

  stats = {} if stats is None else stats
  stats.setdefault("storage_errors", 0)
  path = Path(path)
  if not path.exists():
    raise FileNotFoundError(errno.ENOENT, "bag not found", str(path))
  tmp = None
  if path.is_dir():
    files, zstd_messages, tmp = _folder_files(path, stats)
  else:
    files, zstd_messages = [path], False
  parts, errors = [], []
  for f in files:
    try:
      parts.append(_open_file(f, stats, zstd_messages))
    except BagError as e:
      errors.append(e)
    except OSError as e:
      errors.append(BagError(f"{f}: {e.strerror or e}"))
  if not parts:
    if tmp is not None:
      tmp.cleanup()
    raise errors[0] if len(errors) == 1 else BagError(f"{path}: no readable storage file ({errors[0]})")
  for e in errors:
    _error(stats, str(path), str(e))
  return Bag(path, parts, stats, tmp)
