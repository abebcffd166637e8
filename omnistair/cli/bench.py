"""`omnistair bench lidar|mapping|soak`: commands that print figures (no timed tests)."""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from dataclasses import dataclass

import numpy as np

from omnistair.cli.flags import JsonFlag
from omnistair.cli.output import print_json
from omnistair.deploy.report import percentiles
from omnistair.errors import UsageError
from omnistair.machine import machine_info, machine_label


@dataclass
class RecordedFrame:
  points: np.ndarray  # [N, 3] odometry frame
  sensor_origin: np.ndarray  # [3]
  base_pos: np.ndarray  # [3]
  t: float
  frames_est: list  # foot frames of the control steps until the next fusion
  bases_est: list


def record_frames(n_frames: int, seed: int = 0, segment_names: tuple[str, ...] | None = None) -> list[RecordedFrame]:
  """Real Mid-360 frames (24k rays) from the demo course and route, with the poses between them."""
  from omnistair.sim.courses import demo_course, demo_route
  from omnistair.sim.motion import Route
  from omnistair.sim.pipeline import MappingSim, PipelineCfg

  route = demo_route()
  if segment_names is not None:
    segs = tuple(s for s in route.segments if s.name in segment_names)
    route = Route((2.6, 0.0), 0.0, segs)
  sim = MappingSim(demo_course(), PipelineCfg(with_baseline=False), seed=seed)
  out: list[RecordedFrame] = []
  for step in sim.run(route):
    if step.fused:
      if len(out) >= n_frames:
        break
      out.append(RecordedFrame(step.points_odom, step.sensor_origin, step.est_pos, step.t, [], []))
    if out:
      out[-1].frames_est.append(step.frame_est)
      out[-1].bases_est.append(step.est_pos)
  return out


def _time_map(make_map, frames: list[RecordedFrame], extract_with_base: bool) -> dict[str, float]:
  m = make_map()
  # warm-up: compile numba kernels outside the measurement
  w = make_map()
  w.fuse(frames[0].points, frames[0].sensor_origin, frames[0].base_pos, frames[0].t)
  w.extract(frames[0].frames_est[0], frames[0].t)
  fuse_ms, ext_ms, npts = [], [], 0
  for f in frames:
    t0 = time.perf_counter()
    m.fuse(f.points, f.sensor_origin, f.base_pos, f.t)
    fuse_ms.append((time.perf_counter() - t0) * 1e3)
    npts += f.points.shape[0]
    for k, (fr, b) in enumerate(zip(f.frames_est, f.bases_est)):
      tk = f.t + 0.02 * k
      t0 = time.perf_counter()
      m.extract(fr, tk, b) if extract_with_base else m.extract(fr, tk)
      ext_ms.append((time.perf_counter() - t0) * 1e3)
  out = {**percentiles(fuse_ms, ("median", "p99", "max"), prefix="fusion_ms_"),
         **percentiles(ext_ms, ("median", "p99", "max"), prefix="extract_ms_")}
  out["points_per_s"] = npts / (sum(fuse_ms) / 1e3)
  out["points_per_frame"] = npts / len(frames)
  out["memory_mb"] = m.memory_bytes() / 2**20
  return out


def dense_frames(rec: list[RecordedFrame], points: int) -> list[RecordedFrame]:
  """``points``-point frames from real ones: consecutive frames concatenated until they hold ``points`` returns
  and cut there, each taking its last frame's time and poses (a denser scan of the same scene); the frames do
  not overlap, and an incomplete rest is left out."""
  out, acc = [], []
  for f in rec:
    acc.append(f)
    if sum(a.points.shape[0] for a in acc) >= points:
      out.append(dataclasses.replace(f, points=np.vstack([a.points for a in acc])[:points]))
      acc = []
  return out


# issue targets for the fusion median of an N-point frame (ms, one thread)
FUSION_TARGETS_MS = {24_000: 2.0, 75_000: 5.0}


def mapping(frames: int = 60, points: int = 24_000, seed: int = 0, json_out: JsonFlag = False) -> int:
  """Per-frame fusion and extraction time of the rolling map and the probabilistic baseline, one thread.

  Args:
    frames: number of real 24k-ray Mid-360 frames (demo course, demo route) to fuse.
    points: cloud size of the "N-point frame" figures (fusion_ms_*_<N/1000>k): consecutive real frames
      concatenated and cut at this many points (a real frame returns about 12k of its 24k rays, so 24000
      merges two, 75000 about seven: give --frames 300 or more for enough of them).
    seed: simulation seed.
    json_out: print JSON instead of a table.
  """
  from omnistair.perception.prob_map import ProbElevationMap
  from omnistair.perception.rolling_map import RollingMap

  if frames < 2:
    raise UsageError(f"--frames must be >= 2 (pairs of frames make the 24k-point frames), got {frames}")
  if points < 1:
    raise UsageError(f"--points must be a positive number of points, got {points}")
  rec = record_frames(frames, seed)
  # A real frame returns about half of its 24,000 rays (sky, range, drop, self-filter): consecutive frames
  # merged and cut at --points give the "N-point frame" figures.
  merged = dense_frames(rec, points)
  if len(merged) < 2:
    need = math.ceil(2 * points / max(1.0, np.mean([f.points.shape[0] for f in rec])))
    raise UsageError(f"--frames {frames} make {len(merged)} {points}-point frame(s); give --frames {need} or more")
  ours = _time_map(RollingMap, rec, True)
  base = _time_map(ProbElevationMap, rec, False)
  ours_n = _time_map(RollingMap, merged, True)
  base_n = _time_map(ProbElevationMap, merged, False)
  label = f"{points // 1000}k" if points % 1000 == 0 else str(points)
  result = dict(ours)
  result.update({f"baseline_{k}": v for k, v in base.items()})
  for prefix, r in (("", ours_n), ("baseline_", base_n)):
    result[f"{prefix}fusion_ms_median_{label}"] = r["fusion_ms_median"]
    result[f"{prefix}fusion_ms_p99_{label}"] = r["fusion_ms_p99"]
    result[f"{prefix}points_per_frame_{label}"] = r["points_per_frame"]
  result["frames"] = len(rec)
  result["points"] = points
  result[f"frames_{label}"] = len(merged)
  result["targets"] = {"points_per_s": 1e7, "extract_ms_median": 0.5}
  result["targets_met"] = {"points_per_s_10M": ours["points_per_s"] >= 1e7,
                           "extraction": ours["extract_ms_median"] <= 0.5}
  if points in FUSION_TARGETS_MS:
    result["targets"][f"fusion_ms_median_{label}"] = FUSION_TARGETS_MS[points]
    result["targets_met"][f"fusion_{label}"] = ours_n["fusion_ms_median"] <= FUSION_TARGETS_MS[points]
  print_result(result, json_out, "bench mapping (one thread, real Mid-360 frames)")
  return 0


def soak(minutes: float = 2.0, seed: int = 0, json_out: JsonFlag = False) -> int:
  """Run the rolling map for `minutes` of simulated time (faster than real time) and compare drift.

  A clip of real frames (stepping in place and turning on the demo landing) is replayed in a loop
  while the whole scene is translated at 0.5 m/s, so the window keeps scrolling. "First" and
  "last" are the first and last 10% of the frames after the map has filled (one point lifetime,
  4.5 s), so the ratio measures drift, not the fill-up.

  Args:
    minutes: simulated duration.
    seed: simulation seed.
    json_out: print JSON instead of a table.
  """
  from omnistair.perception.rolling_map import RollingMap

  n_total = int(minutes * 60 / 0.1)
  m = RollingMap()
  warm = int(math.ceil(m.max_age / 0.1))
  if n_total < warm + 20:
    raise UsageError(f"--minutes must cover at least {(warm + 20) * 0.1 / 60:.2f} simulated minutes, got {minutes}")
  clip = record_frames(50, seed, segment_names=("in_place", "turning"))
  ext_ms, ext_frame, fuse_ms, mem, rss = [], [], [], [], []
  wall0 = time.perf_counter()
  for k in range(n_total):
    f = clip[k % len(clip)]
    off = np.array([0.05 * k, 0.0, 0.0])
    t = 0.1 * (k + 1)
    t0 = time.perf_counter()
    m.fuse(f.points + off, f.sensor_origin + off, f.base_pos + off, t)
    fuse_ms.append((time.perf_counter() - t0) * 1e3)
    for j, (fr, b) in enumerate(zip(f.frames_est, f.bases_est)):
      fr2 = dataclasses.replace(fr, x=fr.x + off[0])
      t0 = time.perf_counter()
      m.extract(fr2, t + 0.02 * j, b + off)
      ext_ms.append((time.perf_counter() - t0) * 1e3)
      ext_frame.append(k)
    mem.append(m.memory_bytes())
    rss.append(_rss_bytes())
  wall = time.perf_counter() - wall0
  w = max(1, (n_total - warm) // 10)
  a, b = slice(warm, warm + w), slice(n_total - w, n_total)  # frame windows
  ext_ms, ext_frame = np.asarray(ext_ms), np.asarray(ext_frame)
  first = np.percentile(ext_ms[(ext_frame >= a.start) & (ext_frame < a.stop)], 99)
  last = np.percentile(ext_ms[ext_frame >= b.start], 99)
  mb = lambda v, s: float(np.mean(v[s])) / 2**20
  result = {"simulated_s": n_total * 0.1, "wall_s": wall, "realtime_factor": n_total * 0.1 / wall,
            "warmup_s": warm * 0.1,
            "extract_p99_first_ms": float(first), "extract_p99_last_ms": float(last), "p99_ratio": float(last / first),
            "fusion_p99_first_ms": float(np.percentile(fuse_ms[a], 99)),
            "fusion_p99_last_ms": float(np.percentile(fuse_ms[b], 99)),
            "map_memory_first_mb": mb(mem, a), "map_memory_last_mb": mb(mem, b),
            "rss_first_mb": mb(rss, a), "rss_last_mb": mb(rss, b),
            "resets": m.stats["resets"], "target_p99_ratio": 1.2}
  result["target_met"] = result["p99_ratio"] <= 1.2
  print_result(result, json_out, f"bench soak ({minutes:g} simulated minutes)")
  return 0


def lidar(frames: int = 50, seed: int = 0, json_out: JsonFlag = False) -> int:
  """Mid-360 simulation throughput per 0.1 s frame (24,000 rays) on the default stair scene.

  Args:
    frames: frames to time.
    seed: noise / drop seed.
    json_out: print JSON instead of a table.
  """
  from omnistair.sim.lidar import bench_lidar

  if frames < 1:
    raise UsageError(f"--frames must be >= 1, got {frames}")
  print_result(bench_lidar(n_frames=frames, seed=seed), json_out, "bench lidar")
  return 0


def _rss_bytes() -> int:
  try:
    with open("/proc/self/statm") as f:
      import os

      return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
  except OSError:
    return 0


def print_result(result: dict, json_out: bool, title: str, threads: int | None = 1) -> None:
  """The result with the machine it ran on (key "machine"): JSON, or a table captioned with the machine."""
  result = {**result, "machine": machine_info(threads)}
  label = machine_label(result["machine"])
  if json_out:
    print(f"{title}: {label}", file=sys.stderr)
    print_json(result, indent=2)
    return
  from rich.console import Console
  from rich.table import Table

  table = Table(title=title, caption=label)
  table.add_column("key")
  table.add_column("value", justify="right")
  for k, v in result.items():
    if k != "machine":
      table.add_row(k, f"{v:.4g}" if isinstance(v, float) else str(v))
  Console().print(table)
