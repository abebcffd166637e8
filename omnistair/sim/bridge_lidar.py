"""The simulated G1's Mid-360 on its own thread: a frame cast on a copy of the state (its own ``MjData``)
and published, off the bridge's 500 Hz loop (:mod:`omnistair.sim.dds_bridge`).

A frame is submitted every ``frame_dt`` of simulated time; while the previous one is still being cast, a
new one is skipped and counted. Two injected faults replace a frame's points: ``huge-cloud`` (10^6
points) and ``nan-cloud`` (20,000 NaN points).
"""

from __future__ import annotations

import threading
import time
from typing import Callable

import mujoco
import numpy as np

from omnistair.dds.ros2_msgs import encode_pointcloud2

HUGE_CLOUD_POINTS = 1_000_000
NAN_CLOUD_POINTS = 20_000


class LidarThread:
  """Casts the Mid-360 of ``model`` and hands each cloud (sensor frame, self-filtered) to ``publish(stamp,
  points)``; an error is counted and given to ``on_error(message)``."""

  def __init__(self, model: mujoco.MjModel, seed: int, publish: Callable[[float, np.ndarray], None],
               on_error: Callable[[str], None]):
    from omnistair.sim.lidar import Mid360

    self.model = model
    self.publish = publish
    self.on_error = on_error
    self.data = mujoco.MjData(model)
    self.lidar = Mid360(model, rng=np.random.default_rng([seed, 2]))
    self.frame_dt = self.lidar.cfg.frame_dt
    self._cv = threading.Condition()
    self._job: tuple | None = None
    self._stop = False
    self.busy = False
    self.stats = {"clouds": 0, "skipped_busy": 0, "points": 0, "errors": 0, "scan_ms_max": 0.0}
    self.thread = threading.Thread(target=self._run, name="bridge-lidar", daemon=True)
    self.thread.start()

  def warmup(self) -> None:
    """One scan and one cloud encoding before the real-time loop (the first of each is slow)."""
    mujoco.mj_kinematics(self.model, self.data)
    scan = self.lidar.scan(self.data, stamp=0.0)
    encode_pointcloud2(0.0, scan.points_sensor)

  def submit(self, t: float, stamp: float, state: mujoco.MjData, special: str | None = None) -> bool:
    """Start the frame of time t on a copy of ``state``; False (counted) while the previous one is still
    being cast. ``special``: 'huge-cloud' or 'nan-cloud' instead of the scan."""
    with self._cv:
      if self.busy or self._job is not None:
        self.stats["skipped_busy"] += 1
        return False
      d = self.data
      d.qpos[:] = state.qpos
      d.qvel[:] = state.qvel
      mujoco.mj_kinematics(self.model, d)
      self._job = (t, stamp, special)
      self._cv.notify()
      return True

  def stop(self) -> None:
    with self._cv:
      self._stop = True
      self._cv.notify()
    self.thread.join(timeout=5.0)

  def _run(self) -> None:
    while True:
      with self._cv:
        self._cv.wait_for(lambda: self._job is not None or self._stop)
        if self._stop:
          return
        (t, stamp, special), self._job = self._job, None
        self.busy = True
      try:
        t0 = time.perf_counter()
        if special == "huge-cloud":
          pts = np.random.default_rng(1).uniform(-10, 10, (HUGE_CLOUD_POINTS, 3)).astype(np.float32)
        elif special == "nan-cloud":
          pts = np.full((NAN_CLOUD_POINTS, 3), np.nan, np.float32)
        else:
          scan = self.lidar.scan(self.data, stamp=t)
          pts = scan.points_sensor[~np.asarray(scan.hit_robot, bool)]
        self.publish(stamp, pts)
        self.stats["clouds"] += 1
        self.stats["points"] += int(pts.shape[0])
        self.stats["scan_ms_max"] = max(self.stats["scan_ms_max"], (time.perf_counter() - t0) * 1e3)
      except Exception as e:
        self.stats["errors"] += 1
        self.on_error(f"lidar: {type(e).__name__}: {e}")
      finally:
        with self._cv:
          self.busy = False
