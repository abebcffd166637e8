"""What every bag storage reader shares: the error and topic types, the damage counter, decompression, and
the memory-mapped file the mcap and ROS 1 readers walk.

A reader (:mod:`omnistair.io.storage_sqlite3`, :mod:`omnistair.io.storage_mcap`,
:mod:`omnistair.io.storage_ros1`) has ``kind``, ``topics`` (:class:`TopicInfo` by name), ``counts()``,
``messages(topics)`` (topic, receive time ns, raw bytes) and ``close()``; :mod:`omnistair.io.bag` opens
them. Damage is counted in the stats dict (:func:`count_damage`), never raised past the reader.
"""

from __future__ import annotations

import bz2
import mmap
import struct
from dataclasses import dataclass
from pathlib import Path

from omnistair.errors import InputFileError

DECODE_ERRORS = (ValueError, struct.error, IndexError, KeyError, UnicodeDecodeError, OSError, EOFError,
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


def count_damage(stats: dict, where: str, e: BaseException | str) -> None:
  """One more unreadable region in ``stats`` (``storage_errors``), and what it was (``storage_error``)."""
  stats["storage_errors"] = stats.get("storage_errors", 0) + 1
  stats["storage_error"] = f"{where}: {e if isinstance(e, str) else f'{type(e).__name__}: {e}'}"


def decompress(data: bytes, compression: str, size: int | None = None) -> bytes:
  """``data`` decompressed ('', 'none', 'lz4', 'zstd' or 'bz2'); ValueError when it is not ``size`` bytes then."""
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


class MappedFile:
  """A storage file mapped read-only into memory, which starts with ``magic``: a :class:`BagError` naming the
  file when it is empty (``what`` it should be) or starts otherwise (``not_magic``)."""

  magic = b""
  what = "a bag"
  not_magic = "not a bag"

  def __init__(self, path: Path, stats: dict):
    self.path, self.stats = path, stats
    self._mm: mmap.mmap | None = None
    self._file = path.open("rb")
    try:
      self._mm = mmap.mmap(self._file.fileno(), 0, access=mmap.ACCESS_READ)
    except ValueError as e:  # an empty file
      self._file.close()
      raise BagError(f"{path}: empty file, not {self.what}") from e
    if self._mm[:len(self.magic)] != self.magic:
      self.close()
      raise BagError(f"{path}: {self.not_magic}")

  def close(self) -> None:
    if self._mm is not None:
      self._mm.close()
    self._file.close()
