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

One module per storage reads it (:mod:`omnistair.io.storage_sqlite3`, :mod:`omnistair.io.storage_mcap`,
:mod:`omnistair.io.storage_ros1`, sharing :mod:`omnistair.io.storage_base`); this one finds the storage
files of a path and opens them as one :class:`Bag`.
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterator
from pathlib import Path

from omnistair.io.storage_base import DECODE_ERRORS, BagError, TopicInfo, count_damage
from omnistair.io.storage_mcap import MCAP_MAGIC, McapStorage
from omnistair.io.storage_ros1 import ROS1_MAGIC, Ros1Storage
from omnistair.io.storage_sqlite3 import SQLITE_MAGIC, SqliteStorage

__all__ = ["Bag", "BagError", "TopicInfo", "open_storage"]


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
    count_damage(stats, str(path), f"storage files listed in metadata.yaml are missing: {missing}")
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
      except DECODE_ERRORS as e:  # what decompressed before the damage is kept
        count_damage(stats, p.name, e)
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
    count_damage(stats, str(path), str(e))
  return Bag(path, parts, stats, tmp)
