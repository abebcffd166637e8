"""Bags in every storage (ROS 2 sqlite3 and mcap, ROS 1) read alike, and damaged copies read as far as they are
readable: a malformed sqlite page, an mcap or ROS 1 bag cut at half, a damaged chunk length, bytes flipped
mid-file, a folder whose metadata.yaml was never written. Nothing readable is one line and exit 2."""

import shutil
import sqlite3
import struct

import numpy as np
import pytest
from synthetic_bags import CLOUD, ODOM, storage_file, write_bag

from omnistair.cli.main import main
from omnistair.io.bag import open_storage
from contract_checks import strict_json


def replay_json(path, capsys) -> tuple[int, dict | None, str]:
  rc = main(["replay", "--bag", str(path), "--no-reconstruct", "--json"])
  out, err = capsys.readouterr()
  assert "Traceback" not in err
  return rc, (strict_json(out) if rc == 0 else None), err


def messages(path) -> list[tuple[str, int, bytes]]:
  with open_storage(path) as bag:
    return list(bag.messages([CLOUD, ODOM]))


def make(tmp_path, storage: str, name: str = "bag", **kw):
  path = tmp_path / (f"{name}.bag" if storage == "ros1" else name)
  return write_bag(path, storage=storage, **kw)


STORAGES = ["sqlite3", "mcap", "ros1"]


@pytest.mark.parametrize("storage", STORAGES)
@pytest.mark.parametrize("cloud_type", ["pc2", "livox"])
def test_every_storage_and_cloud_type_replays_the_same(tmp_path, storage, cloud_type, capsys):
  ref = make(tmp_path, "sqlite3", "ref", cloud_type="pc2")
  bag = make(tmp_path, storage, cloud_type=cloud_type)
  rc, doc, err = replay_json(bag, capsys)
  assert rc == 0, err
  rc, want, _ = replay_json(ref, capsys)
  same = ("frames", "clouds", "clouds_fused", "odometry", "coverage_mean", "bad_messages", "storage_errors")
  assert {k: doc[k] for k in same} == {k: want[k] for k in same}
  assert doc["storage"] == {"sqlite3": "ros2-sqlite3", "mcap": "ros2-mcap", "ros1": "ros1"}[storage]
  assert doc["map"] == want["map"]
  assert doc["topics"][CLOUD] == ("sensor_msgs/msg/PointCloud2" if cloud_type == "pc2"
                                  else "livox_ros_driver2/msg/CustomMsg")


@pytest.mark.parametrize("storage", STORAGES)
def test_our_readers_give_what_rosbags_gives_on_an_intact_bag(tmp_path, storage):
  from rosbags.highlevel import AnyReader

  bag = make(tmp_path, storage)
  with AnyReader([bag]) as r:
    want = sorted((c.topic, t, bytes(raw)) for c, t, raw in r.messages())
  got = messages(bag)
  assert sorted(got) == want and len(got) == 57
  assert [t for _, t, _ in got] == sorted(t for _, t, _ in got)  # recording order


def _table_leaves(db, table: str) -> list[tuple[int, int]]:
  """(page number, cells) of every leaf page of an sqlite table's b-tree, left to right."""
  root = sqlite3.connect(db).execute("SELECT rootpage FROM sqlite_master WHERE name = ?", (table,)).fetchone()[0]
  data = db.read_bytes()
  size = struct.unpack(">H", data[16:18])[0] or 65536
  leaves: list = []

  def walk(page: int) -> None:
    base = (page - 1) * size
    head = base + (100 if page == 1 else 0)
    kind, cells = data[head], struct.unpack(">H", data[head + 3:head + 5])[0]
    if kind == 0x0D:
      leaves.append((page, cells))
      return
    assert kind == 0x05, kind
    ptrs = [struct.unpack(">H", data[head + 12 + 2 * i:head + 14 + 2 * i])[0] for i in range(cells)]
    for p in ptrs:
      walk(struct.unpack(">I", data[base + p:base + p + 4])[0])
    walk(struct.unpack(">I", data[head + 8:head + 12])[0])

  walk(root)
  return leaves


def _smash_page(db, page: int) -> None:
  data = bytearray(db.read_bytes())
  size = struct.unpack(">H", data[16:18])[0] or 65536
  data[(page - 1) * size:(page - 1) * size + 8] = b"\xee" * 8  # no b-tree page kind is 0xee
  db.write_bytes(bytes(data))


def test_sqlite_with_a_malformed_page_loses_only_that_pages_rows(tmp_path, capsys):
  bag = make(tmp_path, "sqlite3", seconds=3.0, points=200)  # clouds small enough to hold no overflow pages
  db = storage_file(bag)
  leaves = _table_leaves(db, "messages")
  assert len(leaves) >= 4
  page, lost = leaves[len(leaves) // 2]
  _smash_page(db, page)
  with pytest.raises(sqlite3.DatabaseError, match="malformed"):
    sqlite3.connect(db).execute("SELECT id, data FROM messages").fetchall()
  rc, doc, err = replay_json(bag, capsys)
  assert rc == 0, err
  assert doc["clouds"] + doc["odometry"] == 150 + 27 - lost and doc["storage_errors"] >= 1
  assert "malformed" in doc["storage_error"] and doc["bad_messages"] == 0
  assert doc["clouds_fused"] == doc["clouds"] > 0


def test_sqlite_with_every_message_page_malformed_is_one_line_and_exit_2(tmp_path, capsys):
  bag = make(tmp_path, "sqlite3", points=200)
  db = storage_file(bag)
  for page, _ in _table_leaves(db, "messages"):
    _smash_page(db, page)
  rc, _, err = replay_json(bag, capsys)
  assert rc == 2
  assert err.startswith("omnistair replay: error: ") and err.count("\n") == 1
  assert f"nothing readable on {CLOUD} or {ODOM}" in err and "storage errors" in err and "malformed" in err


@pytest.mark.parametrize("storage", ["mcap", "ros1"])
def test_a_bag_cut_at_half_reads_its_first_half(tmp_path, storage, capsys):
  bag = make(tmp_path, storage, seconds=3.0, points=10_000)  # several 1 MB chunks
  full = messages(bag)
  f = storage_file(bag)
  data = f.read_bytes()
  f.write_bytes(data[:len(data) // 2])
  if storage == "mcap":
    from rosbags.rosbag2 import Reader
    from rosbags.rosbag2.errors import ReaderError

    with pytest.raises(ReaderError):  # rosbags needs the summary at the end
      Reader(f).open()
  got = messages(bag)
  assert got == full[:len(got)] and len(got) >= 0.4 * len(full)
  rc, doc, err = replay_json(bag, capsys)
  assert rc == 0, err
  assert doc["truncated"] is True and doc["storage_errors"] >= 1 and doc["bad_messages"] == 0
  assert doc["clouds"] + doc["odometry"] == len(got) and doc["clouds_fused"] == doc["clouds"] > 0


def test_an_mcap_chunk_with_a_damaged_length_is_read_past(tmp_path, capsys):
  bag = make(tmp_path, "mcap", seconds=3.0, points=10_000)
  full = messages(bag)
  f = storage_file(bag)
  data = bytearray(f.read_bytes())
  chunks, pos = [], 8
  while data[pos] not in (0x02, 0x0F):  # the records of the data section, up to the footer / data end
    if data[pos] == 0x06:
      chunks.append(pos)
    pos += 9 + struct.unpack("<Q", data[pos + 1:pos + 9])[0]
  assert len(chunks) >= 3
  data[chunks[1] + 1:chunks[1] + 9] = struct.pack("<Q", 10 ** 12)
  f.write_bytes(bytes(data))
  got = messages(bag)
  assert got == full  # the reader finds the (uncompressed) chunk's own message records and goes on
  rc, doc, err = replay_json(bag, capsys)
  assert rc == 0, err
  assert doc["storage_errors"] >= 1 and "skipped ahead" in doc["storage_error"]
  assert doc["clouds"] + doc["odometry"] == len(full) and doc["bad_messages"] == 0


@pytest.mark.parametrize("storage", STORAGES)
def test_bytes_flipped_mid_file_never_stop_the_replay(tmp_path, storage, capsys):
  bag = make(tmp_path, storage, seconds=2.0, points=2000)
  n_full = len(messages(bag))
  f = storage_file(bag)
  data = bytearray(f.read_bytes())
  rng = np.random.default_rng(7)
  mid = len(data) // 2
  for i in rng.choice(np.arange(mid - 2000, mid + 2000), 40, replace=False):
    data[i] ^= 0xFF
  f.write_bytes(bytes(data))
  rc, doc, err = replay_json(bag, capsys)
  assert rc == 0, err
  assert doc["clouds"] + doc["odometry"] + doc["bad_messages"] >= 0.5 * n_full and doc["frames"] > 0


def test_a_ros2_folder_without_metadata_yaml_is_read_from_its_storage_file(tmp_path, capsys):
  bag = make(tmp_path, "mcap")
  (bag / "metadata.yaml").unlink()
  rc, doc, err = replay_json(bag, capsys)
  assert rc == 0, err
  assert doc["clouds_fused"] == 7 and doc["odometry"] == 50 and doc["metadata"].startswith("missing")


def test_bare_storage_files_are_bags_too(tmp_path, capsys):
  bag = make(tmp_path, "sqlite3")
  db = tmp_path / "recording.db3"
  shutil.copy(storage_file(bag), db)
  rc, doc, err = replay_json(db, capsys)
  assert rc == 0 and doc["clouds_fused"] == 7, err
  named = tmp_path / "recording.dat"  # the kind of a file is its bytes, not its name
  shutil.copy(db, named)
  rc, doc, err = replay_json(named, capsys)
  assert rc == 0 and doc["storage"] == "ros2-sqlite3", err


def _recompress(src, dst, storage: str, mode: str):
  """A copy of the bag src written by rosbags with compression ``mode``."""
  from omnistair.io.ros2 import typestore

  with open_storage(src) as bag:
    topics = {t: i.msgtype for t, i in bag.topics.items()}
    msgs = list(bag.messages(list(topics)))
  if storage == "ros1":
    from rosbags.rosbag1 import Writer

    w = Writer(dst)
    w.set_compression(getattr(Writer.CompressionFormat, mode))
    store = typestore("ros1")
  else:
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

    w = Writer(dst, version=8, storage_plugin=getattr(StoragePlugin, storage.upper()))
    w.set_compression(getattr(CompressionMode, mode), CompressionFormat.ZSTD)
    store = typestore()
  with w:
    conns = {t: w.add_connection(t, m, typestore=store) for t, m in topics.items()}
    for topic, t, raw in msgs:
      w.write(conns[topic], t, raw)
  return msgs


@pytest.mark.parametrize("storage,mode", [("sqlite3", "MESSAGE"), ("sqlite3", "FILE"), ("mcap", "STORAGE"),
                                          ("mcap", "MESSAGE"), ("ros1", "BZ2"), ("ros1", "LZ4")])
def test_compressed_bags_read_alike(tmp_path, storage, mode):
  src = make(tmp_path, "ros1" if storage == "ros1" else storage, "src")
  dst = tmp_path / ("dst.bag" if storage == "ros1" else "dst")
  want = _recompress(src, dst, storage, mode)
  assert messages(dst) == want and len(want) == 57
