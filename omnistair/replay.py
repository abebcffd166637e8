"""Replay recorded data through the onboard pipeline: clouds + odometry -> rolling map -> EGAU.

Works on a stream of :class:`omnistair.io.ros2.BagEvent` (from a bag, or any source):

* each cloud is put in the odometry frame with the base pose interpolated at its stamp, as the onboard
  controller does (:class:`omnistair.deploy.odometry.OdometryBuffer`: position linear, orientation slerp
  between the two odometry samples around the stamp; after the newest sample its pose is held for up to
  ``max_pose_hold`` s). A cloud stamped before the first odometry sample, later than that hold, or between
  two samples more than ``max_odometry_gap`` s apart (an odometry dropout) is dropped and counted; then the
  base-to-sensor extrinsic (clouds already in the odometry frame, e.g. DLIO's deskewed output, skip that
  transform; the extrinsic still places the sensor origin for the range check);
* a cloud waits for an odometry stamp at or after its own, but at most ``max_pending_clouds`` clouds
  wait: when more arrive, the oldest is matched at once (or dropped, counted), so clouds whose clock
  runs ahead of the odometry's never pile up;
* at ``extract_rate`` Hz of odometry time the local map is extracted for the latest pose, with
  the foot frame's support height at ``base_z - nominal_base_height`` (no joint states are read);
* a reconstructor (the ONNX runner) fills each raw map when given.

Bad input is counted in :class:`ReplayStats`, never raised: an odometry pose with a non-finite position
or quaternion, or a quaternion of (near) zero norm, is dropped (``bad_poses``); one stamped at or before
the previous usable one is dropped (``odometry_out_of_order``); a cloud without a pose at its stamp is
dropped (``clouds_without_pose``); the rolling map counts its own drops
(``ReplayStats.map``, see :mod:`omnistair.perception.rolling_map`).
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from dataclasses import dataclass, field
from typing import Callable, Iterable, Iterator

import numpy as np

from omnistair.deploy.odometry import OdometryBuffer, poses_at
from omnistair.errors import InputWarning
from omnistair.io.extrinsic import g1_mid360
from omnistair.perception.frames import G1_NOMINAL_BASE_HEIGHT, FootFrame, quat_to_mat
from omnistair.perception.inputs import finite_vector
from omnistair.perception.rolling_map import RollingMap, RollingMapCfg, sensor_to_odom


class GuardrailTally:
  """Sums ``LocalMap.info["guardrails"]`` (a flat dict of ints and bools a reconstruction reports) over frames:
  an int is added, a bool counts the frames where it was true; a frame without the dict adds nothing."""

  def __init__(self):
    self.totals: dict[str, int] = {}
    self.frames = 0

  def add(self, guardrails: dict | None) -> None:
    if not guardrails:
      return
    self.frames += 1
    for k, v in guardrails.items():
      if isinstance(v, (bool, np.bool_)):
        self.totals[k] = self.totals.get(k, 0) + int(bool(v))
      elif isinstance(v, (int, np.integer)):
        self.totals[k] = self.totals.get(k, 0) + int(v)


@dataclass(frozen=True)
class ReplayCfg:
  cloud_frame: str = "sensor"
  """'sensor' (raw Livox clouds: the extrinsic applies) or 'odom' (already in the odometry frame)."""
  extract_rate: float = 50.0
  """Local-map extraction rate in odometry time (Hz)."""
  nominal_base_height: float = G1_NOMINAL_BASE_HEIGHT
  """Pelvis height above the support surface (m): of the foot frame, and of the map's terrain band (it replaces
  ``map.base_height`` in the map :func:`replay` builds)."""
  max_pose_hold: float = 0.05
  """A cloud stamped up to this long after the newest odometry sample takes that sample's pose; later, it is
  dropped (s). Before the first sample there is no pose (the onboard rule)."""
  max_odometry_gap: float = 0.2
  """A cloud stamped between two odometry samples more than this apart (a dropout) is dropped (s); 0.2 s is
  10 lost samples of 50 Hz odometry, over which a walking pelvis moves ~0.2 m."""
  odometry_capacity: int = 256
  """Odometry samples kept for the interpolation (256: 2.5 s of 100 Hz odometry, more than the pending clouds
  span)."""
  max_pending_clouds: int = 10
  """Most clouds waiting for a later odometry stamp (10: 1 s of a 10 Hz lidar)."""
  cloud_time_offset: float = 0.0
  """Added to every cloud stamp (s), for a lidar clock offset from the odometry's."""
  deskew: bool = True
  """Clouds with per-point times (Livox CustomMsg, ``BagEvent.point_dt``) in the sensor frame are deskewed:
  each point is placed with the base pose interpolated at its own time (in ``deskew_bins`` time bins), and
  the cloud waits for odometry up to its last point's time."""
  deskew_bins: int = 10
  """Time bins of a deskewed cloud (10: 10 ms each for a 100 ms Mid-360 frame)."""
  cloud_frame_ids: tuple[str, ...] = ()
  """The cloud ``header.frame_id`` values the extrinsic is for ('sensor'); a cloud in another frame is
  warned about once (InputWarning). Empty: not checked. With 'odom' the odometry's frame is expected."""
  map: RollingMapCfg = field(default_factory=RollingMapCfg)


@dataclass
class ReplayFrame:
  t: float
  frame: FootFrame
  height: np.ndarray  # [NX, NY] raw
  invalid: np.ndarray  # [NX, NY]
  recon: np.ndarray | None  # [NX, NY]
  extract_ms: float
  recon_ms: float


@dataclass
class ReplayStats:
  clouds: int = 0
  fused: int = 0
  odometry: int = 0
  clouds_without_pose: int = 0
  bad_poses: int = 0
  """Odometry messages dropped: non-finite position or quaternion, or a quaternion of norm < 1e-6."""
  odometry_out_of_order: int = 0
  """Odometry messages dropped: stamped at or before the previous usable one."""
  deskewed: int = 0
  """Clouds placed point by point with the pose at each point's time."""
  clouds_queue_full: int = 0
  """Clouds matched before an odometry stamp at or after them arrived (more than max_pending_clouds waited)."""
  fuse_ms: list = field(default_factory=list)
  cloud_t: list = field(default_factory=lambda: [np.inf, -np.inf])
  """[first, last] cloud stamp seen (s, after cloud_time_offset)."""
  odom_t: list = field(default_factory=lambda: [np.inf, -np.inf])
  """[first, last] usable odometry stamp (s)."""
  cloud_frames: dict = field(default_factory=dict)
  """Clouds per header.frame_id."""
  odom_frames: dict = field(default_factory=dict)
  """Odometry messages per header.frame_id."""
  map: dict = field(default_factory=dict)
  """The rolling map's counters at the end (RollingMap.stats)."""


def clean_pose(pos, quat) -> tuple[np.ndarray, np.ndarray] | None:
  """(position [3], unit quaternion [4] wxyz) of an odometry pose, or None when it cannot be used."""
  p, q = finite_vector(pos, 3), finite_vector(quat, 4)
  if p is None or q is None:
    return None
  n = float(np.linalg.norm(q))
  return (p, q / n) if n > 1e-6 else None


def deskew(points: np.ndarray, times: np.ndarray, trajectory: tuple[np.ndarray, np.ndarray, np.ndarray],
           p_bs: np.ndarray, r_bs: np.ndarray, bins: int = 10) -> np.ndarray:
  """Sensor-frame points [N, 3] measured at ``times`` [N] (s) in the odometry frame, each with the base pose
  interpolated (:func:`~omnistair.deploy.odometry.poses_at`) at its time bin (``bins`` equal bins over the
  cloud's time span), float64 [N, 3]. ``trajectory``: the base's (t [M], pos [M, 3], quat [M, 4]), as
  :meth:`OdometryBuffer.samples` gives it."""
  t0, t1 = float(times.min()), float(times.max())
  centers = t0 + (np.arange(bins) + 0.5) * (t1 - t0) / bins if t1 > t0 else np.full(1, t0)
  b = np.clip(((times - t0) / max(t1 - t0, 1e-12) * len(centers)).astype(np.int64), 0, len(centers) - 1)
  pos, quat = poses_at(*trajectory, centers)
  r_wb = quat_to_mat(quat)  # [K, 3, 3]
  rot = r_wb @ r_bs  # sensor axes in the odometry frame per bin
  origin = pos + r_wb @ p_bs  # [K, 3]
  pts = np.asarray(points, np.float64)
  edges = np.searchsorted(b, np.arange(len(centers) + 1))
  if edges[-1] == len(b) and np.all(b[1:] >= b[:-1]):  # points in time order (a Livox frame): a product per bin
    out = np.empty_like(pts)
    for j in range(len(centers)):
      a, z = edges[j], edges[j + 1]
      out[a:z] = pts[a:z] @ rot[j].T + origin[j]
    return out
  return np.einsum("nij,nj->ni", rot[b], pts) + origin[b]


def _span(r: list, t: float) -> None:
  r[0], r[1] = min(r[0], t), max(r[1], t)


def replay(events: Iterable, cfg: ReplayCfg = ReplayCfg(), extrinsic: tuple[np.ndarray, np.ndarray] | None = None,
           reconstruct: Callable | None = None, rolling_map: RollingMap | None = None) -> ReplayRun:
  """The pipeline over ``events``, ready to run: iterate the :class:`ReplayRun` for a :class:`ReplayFrame` per
  extraction, then read its ``stats``.

  ``extrinsic``: the sensor's (xyz [3], rotation [3, 3]) in the base frame (default: omnistair's G1 Mid-360,
  :func:`omnistair.io.extrinsic.g1_mid360`). ``reconstruct(local_map) -> height`` is applied to every raw
  :class:`LocalMap` when given (its ``info`` carries the cell inputs a network may take). ``rolling_map``
  replaces the map built from ``cfg``.
  """
  return ReplayRun(events, cfg, extrinsic, reconstruct, rolling_map)


class ReplayRun:
  """One run of :func:`replay`: iterating it streams the frames (events are read as they come, nothing is
  kept), once; :attr:`stats` counts what happened, complete when the iteration has ended."""

  def __init__(self, events: Iterable, cfg: ReplayCfg, extrinsic: tuple[np.ndarray, np.ndarray] | None,
               reconstruct: Callable | None, rolling_map: RollingMap | None):
    if cfg.cloud_frame not in ("sensor", "odom"):
      raise ValueError(f"cloud_frame must be 'sensor' or 'odom', got {cfg.cloud_frame!r}")
    self.cfg, self.reconstruct = cfg, reconstruct
    self.extrinsic = extrinsic if extrinsic is not None else g1_mid360().as_tuple()
    self.map = rolling_map or RollingMap(dataclasses.replace(cfg.map, base_height=cfg.nominal_base_height))
    self.stats = ReplayStats(map=self.map.stats)
    self._events: Iterable | None = events

  def __iter__(self) -> Iterator[ReplayFrame]:
    if self._events is None:
      raise RuntimeError("a ReplayRun runs once; call replay() again for another run")
    events, self._events = self._events, None
    return _run(events, self.cfg, self.map, self.stats, *self.extrinsic, self.reconstruct)


def _run(events: Iterable, cfg: ReplayCfg, m: RollingMap, stats: ReplayStats, p_bs: np.ndarray, r_bs: np.ndarray,
         reconstruct: Callable | None) -> Iterator[ReplayFrame]:
  """The replay loop (see the module docstring): yields the frames, counts into ``stats``."""
  m.warmup()
  odometry = OdometryBuffer(cfg.odometry_capacity, max_hold_s=cfg.max_pose_hold, max_gap_s=cfg.max_odometry_gap)
  pending: list = []  # clouds waiting for an odometry stamp at or after them
  next_extract = -np.inf
  period = 1.0 / cfg.extract_rate
  warned: set = set()

  def fuse(cloud) -> None:
    pose = odometry.pose_at(cloud.t)
    if pose is None:
      stats.clouds_without_pose += 1
      return
    pos, quat = pose
    r_wb = quat_to_mat(quat)
    s_pos, s_mat = pos + r_wb @ p_bs, r_wb @ r_bs  # the sensor origin also serves the range check
    if cfg.cloud_frame == "odom":
      pts = cloud.points
    elif _deskews(cloud):
      pts = deskew(cloud.points, cloud.t + cloud.point_dt, odometry.samples(), p_bs, r_bs, cfg.deskew_bins)
      stats.deskewed += 1
    else:
      pts = sensor_to_odom(cloud.points, s_pos, s_mat)
    t0 = time.perf_counter()
    m.fuse(pts, s_pos, pos, cloud.t)
    stats.fuse_ms.append((time.perf_counter() - t0) * 1e3)
    stats.fused += 1

  def _deskews(cloud) -> bool:
    dt = getattr(cloud, "point_dt", None)
    return (cfg.deskew and cfg.cloud_frame == "sensor" and dt is not None and len(dt) == len(cloud.points)
            and len(dt) > 0 and bool(np.all(np.isfinite(dt))) and float(dt.max()) > float(dt.min()))

  def t_last(cloud) -> float:
    """The time of the cloud's last point (its stamp unless it is deskewed)."""
    return cloud.t + float(cloud.point_dt.max()) if _deskews(cloud) else cloud.t

  def check_frame_id(cloud) -> None:
    fid = cloud.frame_id
    if fid in warned:
      return
    if cfg.cloud_frame == "sensor" and cfg.cloud_frame_ids and fid not in cfg.cloud_frame_ids:
      hint = (" (the odometry's frame: are the clouds already in the odometry frame? --cloud-frame odom)"
              if fid in stats.odom_frames else "")
      warnings.warn(f"clouds are in frame {fid!r}, the sensor extrinsic is for {list(cfg.cloud_frame_ids)}{hint}; "
                    "a cloud from another mount lands in the wrong place (give its extrinsic with --extrinsic)",
                    InputWarning, stacklevel=2)
      warned.add(fid)
    elif cfg.cloud_frame == "odom" and stats.odom_frames and fid not in stats.odom_frames:
      warnings.warn(f"clouds are in frame {fid!r}, the odometry in {sorted(stats.odom_frames)}: with --cloud-frame "
                    "odom they are taken as odometry-frame points", InputWarning, stacklevel=2)
      warned.add(fid)

  for ev in events:
    if ev.kind == "cloud":
      if cfg.cloud_time_offset:
        ev = dataclasses.replace(ev, t=ev.t + cfg.cloud_time_offset)
      stats.clouds += 1
      _span(stats.cloud_t, ev.t)
      stats.cloud_frames[ev.frame_id] = stats.cloud_frames.get(ev.frame_id, 0) + 1
      check_frame_id(ev)
      pending.append(ev)
      while len(pending) > cfg.max_pending_clouds:
        stats.clouds_queue_full += 1
        fuse(pending.pop(0))
    elif ev.kind == "odom":
      stats.odometry += 1
      stats.odom_frames[ev.frame_id] = stats.odom_frames.get(ev.frame_id, 0) + 1
      pose = clean_pose(ev.pos, ev.quat)
      if pose is None or not np.isfinite(ev.t):
        stats.bad_poses += 1
        continue
      if not odometry.add(ev.t, *pose):  # stamped at or before the previous sample
        stats.odometry_out_of_order += 1
        continue
      _span(stats.odom_t, ev.t)
    while pending and odometry.newest_t is not None and odometry.newest_t >= t_last(pending[0]):
      fuse(pending.pop(0))
    if ev.kind == "odom" and ev.t >= next_extract - 1e-6:
      next_extract = ev.t + period
      _, pos, quat = odometry.newest()
      frame = FootFrame.from_base(pos, quat, nominal_height=cfg.nominal_base_height)
      t0 = time.perf_counter()
      lm = m.extract(frame, ev.t, pos)
      ext_ms = (time.perf_counter() - t0) * 1e3
      rec, rec_ms = None, float("nan")
      if reconstruct is not None:
        t0 = time.perf_counter()
        rec = reconstruct(lm)
        rec_ms = (time.perf_counter() - t0) * 1e3
      yield ReplayFrame(ev.t, frame, lm.height, lm.invalid, rec, ext_ms, rec_ms)
  for cloud in pending:  # clouds after the last odometry message
    fuse(cloud)
  stats.map = dict(m.stats)
