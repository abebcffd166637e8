"""Two-rate onboard runtime: fusion on a background thread, extraction on the caller's thread.

``AsyncFusion.submit`` never blocks the caller: it hands the newest cloud to the fusion thread;
if the thread is still busy with an earlier one, the cloud waiting before it is replaced (the
latest frame wins) and counted in ``stats["replaced"]``. Extraction (``RollingMap.extract``) runs
on any thread at any rate and never waits on a fusion (see :mod:`omnistair.perception.rolling_map`).
"""

from __future__ import annotations

import threading

import numpy as np

from omnistair.perception.rolling_map import RollingMap


class AsyncFusion:
  """Background fusion thread for a :class:`RollingMap` (use as a context manager)."""

  def __init__(self, rolling_map: RollingMap):
    self.map = rolling_map
    self._cv = threading.Condition()
    self._pending: tuple | None = None
    self._stop = False
    self._busy = False
    self._thread: threading.Thread | None = None
    self.stats = {"submitted": 0, "replaced": 0, "fused": 0, "errors": 0}
    self.last_error: str | None = None

  def start(self) -> "AsyncFusion":
    """Compile the kernels, then start the fusion thread."""
    self.map.warmup()
    self._stop = False
    self._thread = threading.Thread(target=self._run, name="omnistair-fusion", daemon=True)
    self._thread.start()
    return self

  def submit(self, points: np.ndarray, sensor_origin: np.ndarray, base_pos: np.ndarray, t: float) -> None:
    """Queue one cloud (odometry frame) for fusion; returns at once."""
    with self._cv:
      self.stats["submitted"] += 1
      if self._pending is not None:
        self.stats["replaced"] += 1
      self._pending = (points, sensor_origin, base_pos, t)
      self._cv.notify()

  def wait_idle(self, timeout: float = 5.0) -> bool:
    """Block until no cloud is pending or being fused (for tests and shutdown)."""
    with self._cv:
      return self._cv.wait_for(lambda: self._pending is None and not self._busy, timeout)

  def stop(self) -> None:
    with self._cv:
      self._stop = True
      self._cv.notify_all()
    if self._thread is not None:
      self._thread.join()
      self._thread = None

  def __enter__(self) -> "AsyncFusion":
    return self.start()

  def __exit__(self, *exc) -> None:
    self.stop()

  def _run(self) -> None:
    while True:
      with self._cv:
        self._cv.wait_for(lambda: self._pending is not None or self._stop)
        if self._stop:
          return
        job, self._pending = self._pending, None
        self._busy = True
      try:
        self.map.fuse(*job)
        self.stats["fused"] += 1
      except Exception as e:  # the map itself counts bad input; this guards the thread
        self.stats["errors"] += 1
        self.last_error = f"{type(e).__name__}: {e}"
      finally:
        with self._cv:
          self._busy = False
          self._cv.notify_all()
