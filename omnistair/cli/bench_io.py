"""`omnistair bench decode`: time to turn a recorded cloud message's bytes into points (no timed tests)."""

from __future__ import annotations

import time

import numpy as np

from omnistair.cli.flags import JsonFlag
from omnistair.cli.bench import print_result
from omnistair.errors import UsageError


def _times_ms(fn, repeats: int) -> np.ndarray:
  fn()  # first call outside the measurement (imports, caches)
  out = np.empty(repeats)
  for i in range(repeats):
    t0 = time.perf_counter()
    fn()
    out[i] = (time.perf_counter() - t0) * 1e3
  return out


def _summary(ms: np.ndarray, prefix: str) -> dict[str, float]:
  return {f"{prefix}_ms_median": float(np.median(ms)), f"{prefix}_ms_p99": float(np.percentile(ms, 99)),
          f"{prefix}_ms_max": float(ms.max())}


def decode(points: int = 20_000, repeats: int = 200, generic_repeats: int = 5, seed: int = 0,
           json_out: JsonFlag = False) -> int:
  """Decoding time of one cloud message, one thread: a Livox CustomMsg (numpy, from its CDR bytes, and
  rosbags' generic deserializer) and a PointCloud2 of the same points; and the replay's deskew of the
  decoded CustomMsg (points in time order over 100 ms, 100 Hz odometry of a walking base).

  Args:
    points: points in the message (a Mid-360 frame at 10 Hz holds about 20,000).
    repeats: timed decodings with numpy.
    generic_repeats: timed decodings with rosbags' generic deserializer (slow: a Python object per point).
    seed: seed of the random points.
    json_out: print JSON instead of a table.
  """
  from omnistair.io import livox
  from omnistair.io.ros2 import decode_cloud, typestore, xyz_to_pointcloud2

  if points < 1:
    raise UsageError(f"--points must be >= 1, got {points}")
  if repeats < 1 or generic_repeats < 1:
    raise UsageError(f"--repeats and --generic-repeats must be >= 1, got {repeats} and {generic_repeats}")
  rng = np.random.default_rng(seed)
  pts = rng.uniform(-20, 20, (points, 3)).astype(np.float32)
  off = np.sort(rng.integers(0, 100_000_000, points)).astype(np.uint32)
  raw = livox.encode_cdr(1.7e9, "livox_frame", pts, off, reflectivity=rng.integers(0, 256, points))
  store = typestore()
  got = livox.decode_cdr(raw)
  if not (np.array_equal(got.points, pts) and np.array_equal(got.offset_time, off)):
    raise AssertionError("decode_cdr does not give back the encoded points")  # a bug, not a user error
  pc2 = bytes(store.serialize_cdr(xyz_to_pointcloud2(pts, 1.7e9, "livox_frame"), "sensor_msgs/msg/PointCloud2"))
  result = {"points": points, "custom_msg_bytes": len(raw), "repeats": repeats, "generic_repeats": generic_repeats}
  result |= _summary(_times_ms(lambda: livox.decode_cdr(raw), repeats), "custom_msg_numpy")
  result |= _summary(_times_ms(lambda: store.deserialize_cdr(raw, livox.MSGTYPE), generic_repeats),
                     "custom_msg_generic")
  result |= _summary(_times_ms(lambda: decode_cloud(pc2, "sensor_msgs/msg/PointCloud2"), repeats), "pointcloud2")
  result["speedup_median"] = result["custom_msg_generic_ms_median"] / result["custom_msg_numpy_ms_median"]
  from omnistair.replay import deskew

  p_bs, r_bs = np.array([0.0, 0.0, 0.47]), np.diag([1.0, -1.0, -1.0])  # a mount like the G1's (upside down)
  q = np.array([np.cos(0.05), 0.0, 0.0, np.sin(0.05)])
  k = np.arange(20)
  trajectory = (1.7e9 - 0.05 + 0.01 * k, np.column_stack([0.01 * k, 0.0 * k, np.full(20, 0.78)]), np.tile(q, (20, 1)))
  times = 1.7e9 + got.point_dt
  result |= _summary(_times_ms(lambda: deskew(got.points, times, trajectory, p_bs, r_bs), repeats), "deskew")
  print_result(result, json_out, "bench decode (one cloud message -> points, one thread)", threads=1)
  return 0
