"""``omnistair map serve``: the onboard perception as a node of its own on DDS, without ROS and without a policy.

It reads the Mid-360 clouds (PointCloud2 or Livox CustomMsg) and the odometry exactly as ``deploy run`` does
(:class:`omnistair.dds.sensor_inbox.SensorInbox`: the same readers, limits and counts; the same extrinsic), fuses
the clouds into the rolling map on the fusion thread at their rate (:class:`omnistair.deploy.perception.
OnboardPerception`, as the controller), and every ``1 / rate_hz`` s (50 Hz) on the wall clock:

1. takes the newest odometry pose (a tick without one, or when none arrived for ``odom_timeout_s``, publishes
   nothing and is counted); the foot frame of that pose has its support at ``base_z - nominal_base_height``
   (no joint states are read, as ``omnistair replay``);
2. extracts the policy's 28 x 20 map and reconstructs it with EGAU inside its guardrails (``maps='egau'``; the
   perception's counters count the fallbacks, outliers and clamped cells);
3. rasterizes the rolling map on the published grid and builds its layers (:mod:`omnistair.dds.map_grid`);
4. publishes them as ``grid_map_msgs/msg/GridMap`` (when omnistair's GridMap codec is installed:
   :mod:`omnistair.io.grid_map`) and as a ``sensor_msgs/msg/PointCloud2`` of cell centres
   (:mod:`omnistair.dds.map_points`), both stamped with the odometry time of the extraction, in the odometry's
   frame; with ``record`` they also go to a ROS 2 bag (:class:`omnistair.dds.map_recorder.BagRecorder`).

Nothing raised in a tick ends the loop: it is counted (``tick_errors``). Latencies: a cloud's arrival (and its
publication) to the first published map whose snapshot holds it, and a map's extraction to its publication;
the summary is :func:`omnistair.dds.map_server_summary.map_server_summary`.
"""

from __future__ import annotations

import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from omnistair.dds.map_grid import POLICY_EXTENT, ViewGrid, grid_center, map_layers, policy_cells, rasterize_view
from omnistair.dds.map_points import encode_map_points, map_points
from omnistair.dds.pacing import paced_ticks
from omnistair.dds.ros2_msgs import PointCloud2_, ros_topic
from omnistair.dds.sensor_inbox import SensorInbox
from omnistair.dds.transport import DdsCfg, Node, write_raw
from omnistair.dds.wire_topics import WireTopics
from omnistair.deploy.messages import Cloud
from omnistair.deploy.odometry import OdometryBuffer
from omnistair.deploy.perception import OnboardPerception
from omnistair.perception.frames import G1_NOMINAL_BASE_HEIGHT, FootFrame
from omnistair.perception.guardrails import outlier_cells
from omnistair.perception.rolling_map import RollingMapCfg

MAP_TOPIC = "/omnistair/elevation_map"
POINTS_TOPIC = "/omnistair/elevation_map/points"
POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"


@dataclass(frozen=True)
class MapTopics:
  """The ROS 2 topics ``map serve`` publishes (DDS ``rt/...``)."""

  map: str = MAP_TOPIC
  points: str = POINTS_TOPIC

  def summary(self) -> dict:
    return {"map": ros_topic(self.map), "points": ros_topic(self.points)}


@dataclass(frozen=True)
class MapServeCfg:
  seconds: float | None = None
  """Run time (s) from the start of the loop; None: until interrupted."""
  rate_hz: float = 50.0
  extent: tuple[float, float] = POLICY_EXTENT
  """The published grid's length along x and y of the odometry frame (m)."""
  max_cloud_points: int = 200_000
  """Clouds with more points are refused and counted (as ``deploy run``)."""
  odom_timeout_s: float = 0.1
  """A tick when no odometry sample arrived for this long publishes nothing (the supervisor's odometry timeout; by
  arrival, not by stamp: a lidar computer's clock offset, or a lagging simulation, does not stop the maps)."""
  nominal_base_height: float = G1_NOMINAL_BASE_HEIGHT
  """Pelvis height above the soles (m): the foot frame's support and the rolling map's terrain band."""
  frame_id: str | None = None
  """The maps' ``header.frame_id``; None: the odometry's ``header.frame_id``."""
  switch_interval_s: float = 0.001
  """Python's thread switch interval while running (the 50 Hz loop gets the GIL back within it)."""


def keep_freed_memory() -> bool:
  """Keep freed memory in this process's heap (glibc's ``mallopt``; False elsewhere). Each extraction allocates
  its scratch arrays afresh, ~30 MB for a 4 m x 4 m map with the 'top' statistic: glibc would map them anew and
  return them to the system every time, and on a virtual machine the page faults of touching them again cost
  several times the extraction itself. Allocations
  up to 32 MB (glibc's ceiling) come from the heap, and up to 512 MB of free heap is kept."""
  import ctypes
  import ctypes.util

  try:
    libc = ctypes.CDLL(ctypes.util.find_library("c"))
    m_trim_threshold, m_top_pad, m_mmap_threshold = -1, -2, -3
    return bool(libc.mallopt(m_mmap_threshold, 32 << 20) and libc.mallopt(m_trim_threshold, 512 << 20)
                and libc.mallopt(m_top_pad, 64 << 20))
  except (OSError, AttributeError, TypeError):
    return False


def grid_map_codec():
  """(GridMapMsg, encode_grid_map, GridMap_ IDL type, message type name), or None where omnistair's GridMap codec
  (:mod:`omnistair.io.grid_map`, :mod:`omnistair.dds.grid_map_msgs`) is not installed."""
  try:
    from omnistair.dds.grid_map_msgs import GridMap_
    from omnistair.io.grid_map import GRID_MAP_MSGTYPE, GridMapMsg, encode_grid_map
  except ImportError:
    return None
  return GridMapMsg, encode_grid_map, GridMap_, GRID_MAP_MSGTYPE


class MapServer:
  """The mapping node: :meth:`run` until ``cfg.seconds`` (or ``stop``), then :meth:`summary`."""

  def __init__(self, dds: DdsCfg, topics: WireTopics = WireTopics(), out: MapTopics = MapTopics(),
               cfg: MapServeCfg = MapServeCfg(), maps: str = "egau", recon_model: str | None = None,
               extrinsic: tuple[np.ndarray, np.ndarray] | None = None, threads: int = 1, node: Node | None = None,
               record: str | Path | None = None, grid_map: bool = True,
               providers: tuple[str, ...] | None = None):
    from omnistair.perception.recon_onnx import SHIPPED_MODEL, ReconRunner

    if maps not in ("egau", "raw"):
      raise ValueError(f"maps must be 'egau' or 'raw', got {maps!r}")
    self.dds, self.topics, self.out, self.cfg, self.maps_mode = dds, topics, out, cfg, maps
    self.view = ViewGrid.of_extent(*cfg.extent)
    self.map_cfg = RollingMapCfg(base_height=cfg.nominal_base_height, snapshot_radius=self.view.snapshot_radius())
    self.odometry = OdometryBuffer()
    self.recon = None
    if maps == "egau":
      self.recon = ReconRunner(recon_model if recon_model is not None else SHIPPED_MODEL, num_threads=threads,
                               providers=providers)
    self.perception = OnboardPerception(self.odometry, self.recon, self.map_cfg, asynchronous=True)
    if extrinsic is None:
      from omnistair.io.extrinsic import g1_mid360

      extrinsic = g1_mid360().as_tuple()
    self.sensor_pos_b = np.asarray(extrinsic[0], np.float64)
    self.sensor_mat_b = np.asarray(extrinsic[1], np.float64)
    self.node = node if node is not None else Node(dds)
    self.codec = grid_map_codec() if grid_map else None
    self.w_map = None if self.codec is None else self.node.writer(ros_topic(out.map), self.codec[2])
    self.w_points = self.node.writer(ros_topic(out.points), PointCloud2_)
    self.recorder = None
    if record is not None:
      from omnistair.dds.map_recorder import BagRecorder

      bag_topics = {out.points: POINTCLOUD2}
      if self.codec is not None:
        bag_topics = {out.map: self.codec[3], **bag_topics}
      self.recorder = BagRecorder(record, bag_topics)
    self.record_summary: dict | None = None
    self.inbox: SensorInbox | None = None
    self.stats = {"ticks": 0, "maps_published": 0, "ticks_without_odometry": 0, "ticks_odometry_stale": 0,
                  "tick_errors": 0, "publish_errors": 0, "deadline_misses": 0, "grid_map_bytes": 0, "points_bytes": 0}
    self.last_error: str | None = None
    self.error: str | None = None
    self.guardrails = {"frames": 0, "fallbacks": 0, "outliers": 0, "clamped": 0, "clamped_unmeasured": 0}
    self.times: dict[str, list[float]] = {k: [] for k in ("extraction", "egau", "view", "encode", "write", "tick",
                                                          "late", "extraction_to_publication",
                                                          "cloud_arrival_to_map", "cloud_publication_to_map",
                                                          "odometry_age")}
    self.published_t: list[float] = []
    """Wall time of every published map."""
    self.t0: float | None = None
    self.fusion_stats: dict | None = None
    self.frame_id: str | None = cfg.frame_id
    self._last_snap_t: float | None = None

  # ------------------------------------------------------------------ one tick
  def _feed(self) -> None:
    odom, clouds = self.inbox.drain()
    for o in odom:
      self.odometry.add(o.t, o.pos, o.quat)
    for t, pts in clouds:
      self.perception.add_cloud(Cloud(t, pts, self.sensor_pos_b, self.sensor_mat_b))
    if self.frame_id is None and self.inbox.odom_frame_id:
      self.frame_id = self.inbox.odom_frame_id

  def _reconstruct(self, t: float, frame: FootFrame, pos: np.ndarray):
    """The policy's map through EGAU: (height, invalid, edge, whether the network ran) and its times (ms)."""
    pm = self.perception.policy_map(t, frame, pos)
    g = pm.guardrails or {}
    gr = self.guardrails
    gr["frames"] += 1
    gr["fallbacks"] += int(bool(g.get("fallback")))
    for k in ("outliers", "clamped", "clamped_unmeasured"):
      gr[k] += int(g.get(k, 0))
    if g.get("fallback"):  # the raw map, outliers removed (0 in the cells it holds no height for)
      local = pm.local
      invalid = local.invalid | outlier_cells(local.height, local.invalid, self.recon.guardrails)
      return (pm.height, invalid, pm.edge_prob, False), pm.extract_ms, pm.recon_ms
    return (pm.height, np.zeros(pm.height.shape, bool), pm.edge_prob, True), pm.extract_ms, pm.recon_ms

  def build(self, t: float, pos: np.ndarray, quat: np.ndarray):
    """The map at the odometry pose (``t``, ``pos``, ``quat``): (placed grid, layers, stage times in ms)."""
    frame = FootFrame.from_base(pos, quat, nominal_height=self.cfg.nominal_base_height)
    times = {}
    recon = None
    if self.recon is not None:
      recon, times["extraction"], times["egau"] = self._reconstruct(t, frame, pos)
    p0 = time.perf_counter()
    spec = self.view.placed(float(pos[0]), float(pos[1]))
    raw = rasterize_view(self.perception.map.snapshot, self.map_cfg, spec, t, frame, pos)
    layers = map_layers(raw, recon, frame, None if recon is None else policy_cells(spec, frame))
    times["view"] = (time.perf_counter() - p0) * 1e3
    if self.recon is None:
      times["extraction"] = times["view"]
    return spec, layers, times

  def encode(self, t: float, spec, layers: dict) -> tuple[bytes | None, bytes]:
    """(GridMap sample or None without the codec, PointCloud2 sample) of one map."""
    frame_id = self.frame_id or "odom"
    grid = None
    if self.codec is not None:
      msg_type, encode = self.codec[0], self.codec[1]
      lx, ly = self.view.length
      grid = encode(msg_type(t, frame_id, self.view.resolution, lx, ly, grid_center(spec), layers=layers))
    return grid, encode_map_points(t, frame_id, map_points(spec, layers))

  def tick(self) -> bool:
    """One tick: feed what arrived, publish the map at the newest pose; whether a map was published."""
    self._feed()
    newest = self.odometry.newest()
    if newest is None:
      self.stats["ticks_without_odometry"] += 1
      return False
    t, pos, quat = newest
    arrived = self.inbox.odom_arrived
    if arrived is None or time.time() - arrived > self.cfg.odom_timeout_s:
      self.stats["ticks_odometry_stale"] += 1
      return False
    p0 = time.perf_counter()
    spec, layers, times = self.build(t, pos, quat)
    p1 = time.perf_counter()
    grid, points = self.encode(t, spec, layers)
    p2 = time.perf_counter()
    try:
      if grid is not None:
        write_raw(self.w_map, grid)
      write_raw(self.w_points, points)
    except Exception as e:  # a DDS write error is counted; the loop goes on
      self.stats["publish_errors"] += 1
      self.last_error = f"{type(e).__name__}: {e}"
      return False
    p3 = time.perf_counter()
    now = time.time()
    self.stats["maps_published"] += 1
    self.stats["grid_map_bytes"] += 0 if grid is None else len(grid)
    self.stats["points_bytes"] += len(points)
    self.published_t.append(now)
    tm = self.times
    for k, v in times.items():
      tm[k].append(v)
    tm["encode"].append((p2 - p1) * 1e3)
    tm["write"].append((p3 - p2) * 1e3)
    tm["extraction_to_publication"].append((p3 - p0) * 1e3)
    tm["odometry_age"].append((now - t) * 1e3)
    self._cloud_latency(now)
    if self.recorder is not None:
      if grid is not None:
        self.recorder.put(self.out.map, grid, now)
      self.recorder.put(self.out.points, points, now)
    return True

  def _cloud_latency(self, now: float) -> None:
    snap = self.perception.map.snapshot
    if snap is None or snap.t == self._last_snap_t:
      return
    self._last_snap_t = snap.t
    arrived, published = self.inbox.arrived_at(snap.t), self.inbox.published_at(snap.t)
    if arrived is not None:
      self.times["cloud_arrival_to_map"].append((now - arrived) * 1e3)
    if published is not None:
      self.times["cloud_publication_to_map"].append((now - published) * 1e3)

  # ------------------------------------------------------------------ the loop
  def warmup(self) -> None:
    """Run the view's kernels and encoders once on an empty map (their first calls are slow)."""
    spec = self.view.placed(0.0, 0.0)
    frame = FootFrame(0.0, 0.0, 0.0, 0.0)
    raw = rasterize_view(None, self.map_cfg, spec, 0.0, frame, np.zeros(3))
    z = np.zeros((28, 20), np.float32)
    recon = None if self.recon is None else (z, np.zeros(z.shape, bool), z, True)
    layers = map_layers(raw, recon, frame, policy_cells(spec, frame))
    self.encode(0.0, spec, layers)

  def run(self, stop: threading.Event | None = None) -> dict:
    """Run the loop; returns the summary (:meth:`summary`)."""
    stop = stop if stop is not None else threading.Event()
    keep_freed_memory()
    self.warmup()
    old_switch = sys.getswitchinterval()
    sys.setswitchinterval(self.cfg.switch_interval_s)
    self.inbox = SensorInbox(self.node, self.topics, self.cfg.max_cloud_points).start()
    dt = 1.0 / self.cfg.rate_hz
    self.t0 = time.time()
    try:
      for late_ms in paced_ticks(dt, stop, self.cfg.seconds, self.t0):
        t_start = time.perf_counter()
        self.stats["ticks"] += 1
        try:
          self.tick()
        except Exception as e:  # never let the loop die: counted
          self.stats["tick_errors"] += 1
          self.last_error = f"{type(e).__name__}: {e}"
        tick_ms = (time.perf_counter() - t_start) * 1e3
        self.times["tick"].append(tick_ms)
        self.times["late"].append(late_ms)
        self.stats["deadline_misses"] += int(tick_ms > dt * 1e3)
    except KeyboardInterrupt:
      self.error = "interrupted"
    finally:
      self._shutdown()
      sys.setswitchinterval(old_switch)
    return self.summary()

  def _shutdown(self) -> None:
    if self.inbox is not None:
      self.inbox.stop()
    if self.perception.fusion is not None:
      self.fusion_stats = dict(self.perception.fusion.stats)
    self.perception.close()
    if self.recorder is not None:
      self.record_summary = self.recorder.close()
      self.recorder = None

  def summary(self) -> dict:
    from omnistair.dds.map_server_summary import map_server_summary

    return map_server_summary(self)
