"""A ROS 2 sqlite3 storage file (``.db3``), read row range by row range past malformed pages.

A malformed page loses only the rows it holds: a row range whose query fails is halved down to single
rows, and a row whose data cannot be read is skipped, each counted (:func:`~omnistair.io.storage_base.count_damage`).
Messages come by timestamp. A ``messages`` table whose b-tree edge is damaged is walked up from id 1 until
the rows end.
"""

from __future__ import annotations

import sqlite3
import urllib.parse
from collections.abc import Iterator
from pathlib import Path

from omnistair.io.storage_base import DECODE_ERRORS, BagError, TopicInfo, count_damage, decompress, normalize_msgtype

SQLITE_MAGIC = b"SQLite format 3\x00"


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
          count_damage(self.stats, f"{self.path.name} message row {lo}", e)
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
      count_damage(self.stats, f"{self.path.name} messages", e)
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
          data = decompress(data, "zstd")
      except (sqlite3.DatabaseError, TypeError, *DECODE_ERRORS) as e:
        count_damage(self.stats, f"{self.path.name} message row {i}", e)
        continue
      yield names[tid], t, data

  def close(self) -> None:
    self._con.close()
