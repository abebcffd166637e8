"""Background fusion: submit never blocks, the latest frame wins, extraction runs meanwhile."""

import threading

import numpy as np

from omnistair.perception.fusion import expire_rows, fuse_points
from omnistair.perception.rasterize import rasterize
from omnistair.perception.snapshot import gather_snapshot
from omnistair.perception.frames import FootFrame
from omnistair.perception.rolling_map import RollingMap
from omnistair.perception.runtime import AsyncFusion

SENSOR = np.array([0.0, 0.0, 1.2])
BASE = np.array([0.0, 0.0, 0.78])


def plane(z, n=20000, seed=0):
  rng = np.random.default_rng(seed)
  xy = rng.uniform(-1.2, 1.2, (n, 2))
  return np.column_stack([xy, np.full(n, z)])


def _returns_while_held(lock: threading.Lock, fn) -> list:
  """Run ``fn`` on another thread while ``lock`` (the map's fusion lock) is held; its return value in a list.
  Fails, instead of hanging, when ``fn`` waits on the lock."""
  out = []
  with lock:
    th = threading.Thread(target=lambda: out.append(fn()))
    th.start()
    th.join(timeout=60.0)  # a hang guard, not a latency bound: a call waiting on the lock never returns
    assert not th.is_alive(), "the call waited on the held fusion"
  th.join()
  return out[0]


def test_async_fusion_fuses_latest_and_extracts_meanwhile():
  m = RollingMap()
  frame = FootFrame(0.0, 0.0, 0.0, 0.0)
  with AsyncFusion(m) as fusion:
    fusion.submit(plane(0.0), SENSOR, BASE, 0.1)
    assert fusion.wait_idle()

    def submit_and_extract():
      maps = []
      for k in range(1, 30):
        fusion.submit(plane(0.01 * k, seed=k), SENSOR, BASE, 0.1 * (k + 1))
        maps.append(m.extract(frame, 0.1 * (k + 1)))
      return maps

    # the fusion thread is held (at most one frame taken, waiting on the lock): submit and extract return
    maps = _returns_while_held(m._lock, submit_and_extract)
    assert all(lm.coverage == 1.0 and lm.info["snapshot_t"] == 0.1 for lm in maps)  # the first frame's map
    assert fusion.wait_idle()
  st = fusion.stats
  assert st["submitted"] == 30 and st["fused"] + st["replaced"] == 30 and st["errors"] == 0
  # of the 29 frames sent while held, the thread took at most one; the last one waited, the rest were replaced
  assert st["replaced"] in (27, 28)
  assert m.stats["fused_frames"] == st["fused"]
  assert m.snapshot.t == 3.0  # the last frame is never the one dropped


def test_bad_input_in_the_background_is_counted_not_fatal():
  m = RollingMap()
  with AsyncFusion(m) as fusion:
    fusion.submit("not a cloud", SENSOR, BASE, 0.1)
    assert fusion.wait_idle()
    fusion.submit(plane(0.0), SENSOR, BASE, 0.2)
    assert fusion.wait_idle()
  assert m.stats["bad_frames"] == 1 and m.stats["fused_frames"] == 1
  assert m.extract(FootFrame(0.0, 0.0, 0.0, 0.0), 0.2).coverage == 1.0


def test_a_million_point_cloud_does_not_stall_extraction():
  m = RollingMap()
  frame = FootFrame(0.0, 0.0, 0.0, 0.0)
  with AsyncFusion(m) as fusion:
    fusion.submit(plane(0.0), SENSOR, BASE, 0.1)
    assert fusion.wait_idle()

    def submit_huge_and_extract():
      fusion.submit(plane(0.05, n=1_000_000, seed=1), SENSOR, BASE, 0.2)
      return [m.extract(frame, 0.2) for _ in range(20)]

    # extractions while the huge cloud's fusion is held read the last snapshot, whole
    maps = _returns_while_held(m._lock, submit_huge_and_extract)
    assert all(lm.coverage == 1.0 and lm.info["snapshot_t"] == 0.1 for lm in maps)
    assert fusion.wait_idle(timeout=60.0)
  assert m.stats["decimated_points"] == 800_000 and m.snapshot.t == 0.2
  # and a fusion running leaves the interpreter to the extraction: its compiled kernels release the GIL
  # (how long an extraction takes meanwhile is a benchmark's figure, not a test's)
  for kernel in (fuse_points, expire_rows, gather_snapshot, rasterize):
    assert kernel.targetoptions["nogil"], kernel
