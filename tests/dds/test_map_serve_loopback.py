"""`map serve` on loopback against the simulated G1 (`deploy bridge`) and against a played recording (`play`).

Every process binds to the loopback interface with this session's domain id and is ended by the test (SIGTERM:
the map server prints its summary and exits 0); they run under the real-time scheduler where the OS allows it.
The bridge needs a policy for its physics: the shipped
unitree_rl_lab folder; nothing commands the motors, so the bridge holds the default pose on its gantry and the
G1 stands. Standing, the head-mounted Mid-360 sees no ground within ~0.9 m (docs/perception.md), so the policy's
1.4 m x 1.0 m map stays empty (EGAU's guardrails fall back, counted): the floor and the step are read on a
4 m x 4 m map, the rate on the policy's map.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from omnistair.dds.transport import DdsCfg, Node, matched_writers, take_raw
from omnistair.grid import GRID

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_dds_loopback import Proc as LoopbackProc, _priority, read_status  # noqa: E402

CLI = [sys.executable, "-m", "omnistair.cli.main"]
POLICY = str(Path(__file__).resolve().parents[2] / "omnistair" / "assets" / "policies" / "unitree_rl_lab_g1_velocity")
STEP_YAML = """name: step
features:
  - type: stairs
    origin: [1.0, 0.0]
    yaw: 0.0
    width: 2.0
    treads: [2.0]
    risers: [0.15]
"""
"""Flat ground with one 0.15 m step, its edge 1 m ahead of the start, 2 m wide, 2 m deep."""
MIN_RATE_HZ = 45.0
"""The policy's map at 50 Hz: at least this many maps a second arrive."""
CELL_TOL_M = 0.03
MEDIAN_TOL_M = 0.01
MAX_TOL_M = 0.05
"""The floor and the step's tread read their heights within 3 cm in 99 % of their cells and within 1 cm in the
median (the rolling map's flat-surface error, F-MAE 3-5 mm walking, docs/results.md; its 'top' statistic reads
the highest level of a cell, ~7 mm above the floor here); no cell further than 5 cm (the few beyond 3 cm lie at
the inner rim of the sensor's ring, 0.9-1.2 m from the base, where its grazing returns are sparse). The tread's
cells within 0.1 m of its edges are left out (E-MAE 3-8 cm)."""


class Proc(LoopbackProc):
  """A CLI process of the loopback tests (tests/dds/test_dds_loopback.py) that ends with its JSON summary."""

  def stop(self, timeout: float = 60.0) -> dict:
    """SIGTERM, then the JSON summary (exit code 0 asserted)."""
    if self.p.poll() is None:
      self.p.send_signal(signal.SIGTERM)
    rc = self.p.wait(timeout)
    err = self.err.read_text()
    assert rc == 0, err[-3000:]
    return json.loads(self.out.read_text())


class MapReader:
  """GridMaps of one topic, decoded, with their arrival times."""

  def __init__(self, node: Node, topic: str):
    from omnistair.dds.grid_map_msgs import GridMap_

    self.r = node.reader(topic, GridMap_, depth=256, wait=False)
    self.maps: list = []
    self.arrived: list[float] = []

  def poll(self) -> None:
    from omnistair.io.grid_map import decode_grid_map

    for raw, _ in take_raw(self.r, 256):
      self.maps.append(decode_grid_map(raw))
      self.arrived.append(time.time())


def cells_xy(m) -> np.ndarray:
  x, y = np.meshgrid(m.x_centers(), m.y_centers(), indexing="ij")
  return np.stack([x, y], axis=-1)


@pytest.mark.slow
def test_maps_of_the_standing_g1_floor_step_rate_and_faults(tmp_path, domain_id):
  """Bridge (step 1 m ahead) + two map servers (the policy's map at 50 Hz, a 4 m x 4 m one at 10 Hz) + a
  subscriber: the policy's maps arrive at >= 45 Hz; the floor around the start reads 0 within 3 cm and the step
  0.15 m; a 10^6-point cloud, a NaN cloud and the odometry stopped are counted by both servers, which go on."""
  d = str(domain_id + 11)
  (tmp_path / "step.yaml").write_text(STEP_YAML)
  small = Proc(tmp_path, "small", "map", "serve", "--domain-id", d, "--json")
  large = Proc(tmp_path, "large", "map", "serve", "--domain-id", d, "--extent", "4", "4", "--rate-hz", "10",
               "--map-topic", "/omnistair/elevation_map_4m", "--points-topic", "/omnistair/elevation_map_4m/points",
               "--json")
  bridge = None
  node = Node(DdsCfg(int(d)))
  r_small, r_large = MapReader(node, "rt/omnistair/elevation_map"), MapReader(node, "rt/omnistair/elevation_map_4m")
  status = tmp_path / "bridge_status.json"
  try:
    small.wait_stderr("map serve: on DDS", 120)
    large.wait_stderr("map serve: on DDS", 120)
    t0 = time.time()
    while not (matched_writers(r_small.r) and matched_writers(r_large.r)):
      assert time.time() - t0 < 30
      time.sleep(0.05)
    bridge = Proc(tmp_path, "bridge", "deploy", "bridge", "--policy", POLICY, "--terrain-spec",
                  str(tmp_path / "step.yaml"), "--domain-id", d, "--seconds", "16", "--status", str(status),
                  "--fault", "huge-cloud@8", "nan-cloud@9", "stop-odometry@12", "--json")
    before_stop = t_fault = None
    while bridge.p.poll() is None:
      r_small.poll()
      r_large.poll()
      s = read_status(status)
      if t_fault is None and s is not None and s["simulated_s"] >= 7.0:
        t_fault = time.time()  # about 1 s before the first fault
      if before_stop is None and s is not None and s["simulated_s"] >= 11.0 and r_large.maps:
        before_stop = r_large.maps[-1]  # the last 4 m map before the odometry stops
      time.sleep(0.02)
    assert bridge.p.wait() == 0, bridge.err.read_text()[-3000:]
    b = json.loads(bridge.out.read_text())
    time.sleep(1.0)
    r_small.poll()
    r_large.poll()
    res_s, res_l = small.stop(), large.stop()
  finally:
    for p in (small, large, bridge):
      if p is not None:
        p.kill()
  assert b["fell_at"] is None and b["clouds_published"] > 100
  # the policy's maps: rate before the faults, every one received, each stamped with an odometry time in the
  # odometry frame (the bridge casting the 10^6-point cloud stalls its odometry: ticks without one publish nothing)
  arr = np.array(r_small.arrived)
  window = arr[(arr >= arr[0] + 1.0) & (arr <= t_fault)]
  rate = (window.size - 1) / (window[-1] - window[0])
  assert rate >= MIN_RATE_HZ and window[-1] - window[0] > 3.0, (rate, res_s["interval_ms"], b["max_lag_ms"])
  assert len(r_small.maps) >= 0.98 * res_s["maps_published"] > 300
  assert all(m.frame_id == "odom" and (m.length_x, m.length_y) == pytest.approx((1.4, 1.0)) for m in r_small.maps)
  assert res_s["guardrails"]["frames"] == res_s["maps_published"]  # EGAU ran (or fell back) on every map
  for res in (res_s, res_l):
    lat = res["latency_ms"]
    assert lat["cloud_arrival_to_map"]["n"] > 50 and lat["extraction_to_publication"]["n"] == res["maps_published"]
    assert res["machine"]["logical_cores"] >= 1
  # the floor and the step on the 4 m map
  m = before_stop
  assert m is not None and (m.length_x, m.length_y) == pytest.approx((4.0, 4.0))
  h, xy = m.layers["elevation_raw"], cells_xy(m)
  x, y = xy[..., 0], xy[..., 1]
  seen = np.isfinite(h)
  floor = seen & (np.hypot(x, y) < 2.0) & ((x < 0.9) | (np.abs(y) > 1.1))
  tread = seen & (x > 1.0 + 0.1) & (x < 3.0 - 0.1) & (np.abs(y) < 1.0 - 0.1)
  assert floor.sum() > 400 and tread.sum() > 100, (floor.sum(), tread.sum())
  for cells, z in ((floor, 0.0), (tread, 0.15)):
    err = h[cells] - z
    assert abs(np.median(err)) < MEDIAN_TOL_M and np.mean(np.abs(err) < CELL_TOL_M) >= 0.99, \
      (z, np.median(err), np.percentile(np.abs(err), [90, 99, 100]))
    assert np.abs(err).max() < MAX_TOL_M
  assert np.array_equal(m.layers["valid"] == 1, seen) and (m.layers["confidence"][seen] > 0).all()
  # the faults: counted by both servers, which kept going
  for res in (res_s, res_l):
    dr = res["drops"]
    assert (dr["clouds_oversize"], dr["clouds_empty"], dr["cloud_points_nonfinite"]) == (1, 1, 20000), dr
    assert dr["ticks_odometry_stale"] > 0 and dr["tick_errors"] == 0 and dr["publish_errors"] == 0
    assert res["error"] is None and res["last_error"] is None
  assert res_s["drops"]["ticks_odometry_stale"] >= 50  # 1 s and more of 50 Hz


def match_replay(maps, offset: float, rep) -> tuple[int, list[np.ndarray], list[np.ndarray]]:
  """(maps matched with a replay frame of the same odometry stamp, per matched map |raw - replay raw| over the cells
  both measure and |elevation - replay EGAU| over EGAU's window), heights in the odometry frame (replay's + its
  support z), each published cell against the replay cell that holds its centre."""
  rt = rep["t"]
  d_raw, d_egau, n = [], [], 0
  for m in maps:
    t = m.stamp - offset
    k = int(np.argmin(np.abs(rt - t)))
    if abs(rt[k] - t) > 1e-4:
      continue
    n += 1
    fx, fy, fz, yaw = rep["frame"][k]
    xy = cells_xy(m)
    dx, dy = xy[..., 0] - fx, xy[..., 1] - fy
    i, j, inside = GRID.cell_index(np.cos(yaw) * dx + np.sin(yaw) * dy, -np.sin(yaw) * dx + np.cos(yaw) * dy)
    raw, e = m.layers["elevation_raw"], m.layers["elevation"]
    both = inside & np.isfinite(raw) & ~rep["invalid"][k][i, j]
    d_raw.append(np.abs(raw[both] - (rep["raw"][k][i, j][both] + fz)))
    win = inside & np.isfinite(e)
    d_egau.append(np.abs(e[win] - (rep["recon"][k][i, j][win] + fz)))
  return n, d_raw, d_egau


@pytest.mark.slow
def test_a_played_recording_gives_the_maps_of_replay(tmp_path, domain_id):
  """`omnistair record` (the demo course, walking up to its stairs) played on DDS with `omnistair play --restamp`
  through `map serve --record`, against `omnistair replay` of the same bag: every published map has a replay
  frame of its odometry stamp, and a map holding the same clouds as replay's frame has replay's EGAU map as its
  elevation layer (>= 99 % of the cells within 1 cm; not all: the server fuses each cloud on arrival with the
  newest pose held, replay with the pose interpolated at the cloud's stamp). Replay fuses a cloud before the
  frame of the first odometry at or after its stamp; the server fuses it on its own thread as it arrives, so the
  map of a tick just after a cloud arrived may not hold it yet: at least 75 % of the maps agree (measured 96-99 %
  on this project's 2-core VM, fewer the more it is loaded). The raw layer, rasterized on the odometry
  frame's grid, agrees with replay's foot-frame raw map within 1 cm on >= 85 % of the cells both measure (measured
  97 %: the rest are cells across a riser, which the two grids split differently, and the maps above)."""
  from omnistair.io.bag import open_storage
  from omnistair.io.grid_map import decode_grid_map

  bag, rep_out, served = tmp_path / "bag", tmp_path / "replay", tmp_path / "served"
  env = {**os.environ, "PYTHONUNBUFFERED": "1"}
  for args in (["record", "--out", str(bag), "--seconds", "6"], ["replay", "--bag", str(bag), "--out", str(rep_out)]):
    p = subprocess.run([*CLI, *args], capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
  d = str(domain_id + 13)
  server = Proc(tmp_path, "serve", "map", "serve", "--domain-id", d, "--record", str(served), "--json")
  try:
    server.wait_stderr("map serve: on DDS", 120)
    play = subprocess.run([*CLI, "play", "--bag", str(bag), "--domain-id", d, "--restamp", "--wait", "30", "--json"],
                          capture_output=True, text=True, env=env, timeout=300, preexec_fn=_priority)
    assert play.returncode == 0, play.stderr[-2000:]
    time.sleep(1.0)
    res = server.stop()
  finally:
    server.kill()
  offset = json.loads(play.stdout)["restamp_offset_s"]
  with open_storage(served) as b:
    maps = [decode_grid_map(bytes(raw)) for _, _, raw in b.messages(["/omnistair/elevation_map"])]
  assert len(maps) == res["maps_published"] == res["record"]["topics"]["/omnistair/elevation_map"] > 250
  rep = np.load(rep_out / "maps.npz")
  n, d_raw, d_egau = match_replay(maps, offset, rep)
  assert n >= 0.98 * len(maps)
  per_map = np.array([(e < 0.01).mean() for e in d_egau if e.size])
  agree = float((per_map >= 0.99).mean())
  raw = np.concatenate(d_raw)
  print(f"maps agreeing with replay: {agree:.3f} of {per_map.size}; raw cells within 1 cm: {(raw < 0.01).mean():.3f}")
  assert per_map.size > 200 and agree >= 0.75, np.percentile(per_map, [10, 25, 50])
  assert (raw < 0.01).mean() >= 0.85 and raw.size > 50_000
  assert res["drops"]["clouds_without_pose"] == 0 and res["perception"]["fused_frames"] == 60
