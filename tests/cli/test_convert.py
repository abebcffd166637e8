"""`omnistair convert`: .npy / .pcd / .ply files with poses -> a bag `omnistair replay` reads; a real curb scan
converted and replayed reads its ground and its curb top at the right heights."""

import struct
from pathlib import Path

import numpy as np
import pytest

from omnistair.cli.main import main
from omnistair.io.pointfiles import lzf_decompress, read_points, read_tum
from contract_checks import one_error_line, strict_json

CURB = Path(__file__).resolve().parents[1] / "data" / "curb_w_grass_decimated.npy"


PTS = np.array([[1.0, 2.0, 3.0], [-0.5, 0.25, 4.0], [7.0, -8.0, 0.125]], np.float32)


def write_pcd(path: Path, mode: str, pts: np.ndarray = PTS) -> None:
  n = len(pts)
  rgb = np.arange(n, dtype=np.uint32)
  head = (f"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F U\nCOUNT 1 1 1 1\nWIDTH {n}\n"
          f"HEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {mode}\n").encode()
  if mode == "ascii":
    body = "".join(f"{x} {y} {z} {c}\n" for (x, y, z), c in zip(pts.tolist(), rgb)).encode()
  elif mode == "binary":
    rec = np.zeros(n, [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<u4")])
    rec["x"], rec["y"], rec["z"], rec["rgb"] = pts[:, 0], pts[:, 1], pts[:, 2], rgb
    body = rec.tobytes()
  else:  # binary_compressed: column-major, LZF; literal runs only (a valid LZF stream)
    cols = pts[:, 0].tobytes() + pts[:, 1].tobytes() + pts[:, 2].tobytes() + rgb.tobytes()
    lzf = b"".join(bytes([len(cols[i:i + 32]) - 1]) + cols[i:i + 32] for i in range(0, len(cols), 32))
    body = struct.pack("<II", len(lzf), len(cols)) + lzf
  path.write_bytes(head + body)


def write_ply(path: Path, fmt: str, pts: np.ndarray = PTS) -> None:
  head = (f"ply\nformat {fmt} 1.0\ncomment made by a test\nelement vertex {len(pts)}\nproperty float x\n"
          "property float y\nproperty float z\nproperty uchar red\nelement face 1\n"
          "property list uchar int vertex_indices\nend_header\n").encode()
  if fmt == "ascii":
    body = "".join(f"{x} {y} {z} 7\n" for x, y, z in pts.tolist()).encode() + b"3 0 1 2\n"
  else:
    o = "<" if fmt == "binary_little_endian" else ">"
    body = b"".join(struct.pack(o + "fffB", *p, 7) for p in pts.tolist()) + struct.pack(o + "Biii", 3, 0, 1, 2)
  path.write_bytes(head + body)


@pytest.mark.parametrize("mode", ["ascii", "binary", "binary_compressed"])
def test_pcd_files_read(tmp_path, mode):
  write_pcd(tmp_path / "a.pcd", mode)
  np.testing.assert_array_equal(read_points(tmp_path / "a.pcd"), PTS)


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian", "binary_big_endian"])
def test_ply_files_read(tmp_path, fmt):
  write_ply(tmp_path / "a.ply", fmt)
  np.testing.assert_array_equal(read_points(tmp_path / "a.ply"), PTS)


def test_npy_files_read_plain_and_structured(tmp_path):
  np.save(tmp_path / "a.npy", np.column_stack([PTS, np.ones(3)]).astype(np.float64))
  np.testing.assert_array_equal(read_points(tmp_path / "a.npy"), PTS)
  rec = np.zeros(3, [("i", "f4"), ("x", "f4"), ("y", "f4"), ("z", "f4")])
  rec["x"], rec["y"], rec["z"] = PTS.T
  np.save(tmp_path / "b.npy", rec)
  np.testing.assert_array_equal(read_points(tmp_path / "b.npy"), PTS)


def test_lzf_back_references():
  assert lzf_decompress(b"\x02abc\x80\x02", 9) == b"abcabcabc"  # 3 literals, then 6 bytes from 3 back
  with pytest.raises(ValueError):
    lzf_decompress(b"\x02abc\x80\x09", 9)  # a reference before the start


def test_tum_trajectories_read_w_last_and_sorted(tmp_path):
  p = tmp_path / "traj.txt"
  p.write_text("# t x y z qx qy qz qw\n1.0 1 2 3 0 0 0 2\n0.5, 0, 0, 0, 0, 0, 1, 0\n")
  t, pos, q = read_tum(p)
  assert t.tolist() == [0.5, 1.0] and pos[1].tolist() == [1, 2, 3]
  np.testing.assert_array_equal(q, [[0, 0, 0, 1], [1, 0, 0, 0]])


def test_a_real_curb_scan_converted_and_replayed_reads_its_ground_and_curb(tmp_path, capsys):
  bag = tmp_path / "curb"
  # the scan is in a robot-centric odometry frame with the ground at z = -0.641: the pelvis stands 0.78 above it
  assert main(["convert", "--clouds", str(CURB), "--pose", "0", "0", "0.139", "1", "0", "0", "0", "--repeat", "10",
               "--points-frame", "odom", "--out", str(bag), "--json"]) == 0
  doc = strict_json(capsys.readouterr().out)
  assert doc["clouds"] == 10 and doc["points"] == 10 * 3059 and doc["frame_id"] == "odom"
  assert main(["replay", "--bag", str(bag), "--cloud-frame", "odom", "--no-reconstruct", "--out",
               str(tmp_path / "out"), "--json"]) == 0
  rep = strict_json(capsys.readouterr().out)
  assert rep["clouds_fused"] == 10 and rep["bad_messages"] == 0
  maps = np.load(tmp_path / "out" / "maps.npz")
  raw, inv = maps["raw"][-1], maps["invalid"][-1]
  x = -0.7 + 0.05 * (np.arange(28) + 0.5)
  ground = raw[(x > -0.6) & (x < -0.2)][~inv[(x > -0.6) & (x < -0.2)]]
  curb = raw[(x > -0.05) & (x < 0.15)][~inv[(x > -0.05) & (x < 0.15)]]
  assert ground.size >= 20 and curb.size >= 10
  assert abs(np.median(ground)) < 0.01 and abs(np.median(curb) - 0.163) < 0.01  # README: 0.163 m rise


def test_files_with_a_trajectory_pair_row_by_row_and_odometry_is_interpolated(tmp_path, capsys):
  for k in range(3):
    np.save(tmp_path / f"frame_{k * 5}.npy", PTS + k)  # natural order: frame_0, frame_5, frame_10
  traj = tmp_path / "traj.txt"
  traj.write_text("10.0 0 0 0.78 0 0 0 1\n10.1 0.1 0 0.78 0 0 0 1\n10.2 0.2 0 0.78 0 0 0.7071068 0.7071068\n")
  out = tmp_path / "bag"
  assert main(["convert", "--clouds", str(tmp_path), "--poses", str(traj), "--out", str(out), "--storage", "mcap",
               "--cloud-type", "livox", "--json"]) == 0
  doc = strict_json(capsys.readouterr().out)
  assert doc["cloud_stamps"] == [10.0, 10.2] and doc["odometry"] == 11 and doc["cloud_type"].startswith("livox")
  from omnistair.io.ros2 import read_bag

  events = list(read_bag(out, "/livox/lidar", "/dlio/odom_node/odom"))
  clouds = [e for e in events if e.kind == "cloud"]
  odom = [e for e in events if e.kind == "odom"]
  assert [c.t for c in clouds] == [10.0, 10.1, 10.2]
  for k, c in enumerate(clouds):
    np.testing.assert_array_equal(c.points, PTS + k)
  mid = odom[5]  # t = 10.1 exactly, and t = 10.15 halfway through the 90 degree turn
  np.testing.assert_allclose(mid.pos, [0.1, 0, 0.78], atol=1e-9)
  np.testing.assert_allclose(odom[8].quat, [np.cos(np.pi / 8 * 1.2), 0, 0, np.sin(np.pi / 8 * 1.2)], atol=1e-6)


def test_convert_errors_are_one_line(tmp_path, capsys):
  np.save(tmp_path / "a.npy", PTS)
  (tmp_path / "bad.ply").write_text("not a ply")
  traj = tmp_path / "traj.txt"
  traj.write_text("0 0 0 0 0 0 0 1\n0.05 0 0 0 0 0 0 1\n")
  pose = ["--pose", "0", "0", "0.78", "1", "0", "0", "0"]
  cases = [
    (["--clouds", str(tmp_path / "a.npy"), "--out", str(tmp_path / "o1")], "give the robot's poses"),
    (["--clouds", str(tmp_path / "none.npy"), *pose, "--out", str(tmp_path / "o2")], "point file not found"),
    (["--clouds", str(tmp_path / "bad.ply"), *pose, "--out", str(tmp_path / "o3")], "bad.ply: not a PLY file"),
    (["--clouds", str(tmp_path / "a.npy"), "--repeat", "3", "--poses", str(traj), "--out", str(tmp_path / "o4")],
     "every cloud needs a pose at its stamp"),
    (["--clouds", str(tmp_path / "a.npy"), *pose, "--out", str(tmp_path)], "exists"),
  ]
  for args, message in cases:
    assert main(["convert", *args]) == 2
    one_error_line(capsys.readouterr().err, "convert", message)
  assert not any((tmp_path / f"o{i}").exists() for i in range(1, 5))
