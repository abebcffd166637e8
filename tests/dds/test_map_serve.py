"""`map serve` without the simulation: the published grid and its layers against the policy's extraction, the
PointCloud2 and GridMap samples, the server on loopback DDS in this process fed synthetic clouds and odometry (bad
ones counted), its bag, and the CLI's one-line user errors."""

import math
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from omnistair.dds import ros2_msgs as rm
from omnistair.dds.map_grid import (LAYERS, POLICY_EXTENT, RAW_LAYERS, ViewGrid, grid_center, map_layers,
                                    policy_cells, policy_layer, rasterize_view)
from omnistair.dds.map_points import POINT_FIELDS, decode_map_points, encode_map_points, map_points
from omnistair.dds.transport import DdsCfg, Node, matched_readers, matched_writers, take_raw, write_raw
from omnistair.grid import GRID
from omnistair.io import livox
from omnistair.perception.frames import FootFrame, quat_to_mat, yaw_to_quat
from omnistair.perception.rolling_map import RollingMap, RollingMapCfg

CLI = [sys.executable, "-m", "omnistair.cli.main"]


def floor_and_step(n: int = 20000, seed: int = 0, step_x: float = 0.4, rise: float = 0.15, r_max: float = 2.0):
  """Points of a floor at z = 0 with a step of ``rise`` for x > ``step_x``, over a disc of ``r_max`` (odometry
  frame)."""
  rng = np.random.default_rng(seed)
  x, y = rng.uniform(-r_max, r_max, n), rng.uniform(-r_max, r_max, n)
  hole = (x > -0.35) & (x < -0.15) & (y > 0.1) & (y < 0.3)  # a patch nothing was seen in
  return np.column_stack([x, y, np.where(x > step_x, rise, 0.0)])[~hole]


def fused_map(cfg=RollingMapCfg(), frames: int = 3) -> RollingMap:
  m = RollingMap(cfg)
  m.warmup()
  for k in range(frames):
    m.fuse(floor_and_step(seed=k), np.array([0.0, 0.0, 1.2]), np.array([0.0, 0.0, 0.78]), 1.0 + 0.1 * k)
  return m


# ------------------------------------------------------------------------------------------ the grid
def test_extent_cells_and_placement():
  v = ViewGrid.of_extent(*POLICY_EXTENT)
  assert (v.nx, v.ny) == GRID.shape and v.length == pytest.approx(POLICY_EXTENT)
  assert ViewGrid.of_extent(4.0, 4.0).shape == (80, 80)
  for bad in ((1.43, 1.0), (0.0, 1.0), (math.nan, 1.0), (1.0, -0.05)):
    with pytest.raises(ValueError, match="whole number"):
      ViewGrid.of_extent(*bad)
  spec = v.placed(0.31, -0.12)  # borders on the 0.05 m lattice, the centre within half a cell of the base
  for lo in (spec.x_min, spec.y_min):
    assert abs(lo / 0.05 - round(lo / 0.05)) < 1e-9
  cx, cy, cz = grid_center(spec)
  assert abs(cx - 0.31) <= 0.025 + 1e-9 and abs(cy + 0.12) <= 0.025 + 1e-9 and cz == 0.0
  assert v.snapshot_radius() == RollingMapCfg().snapshot_radius  # the policy's map needs no more
  assert ViewGrid.of_extent(4.0, 4.0).snapshot_radius() == pytest.approx(0.5 * math.hypot(4, 4) + 0.15)


def test_view_raster_is_the_policy_extraction_where_the_grids_coincide():
  """With the base on a lattice point, heading 0: the published grid of the default extent is the policy's grid,
  and its raster (odometry z) the policy's extraction (foot-frame heights) + the support height, cell for cell."""
  m = fused_map()
  frame = FootFrame(0.0, 0.0, 0.02, 0.0)
  base = np.array([0.0, 0.0, 0.80])
  local = m.extract(frame, 1.3, base)
  spec = ViewGrid().placed(0.0, 0.0)
  assert (spec.x_min, spec.y_min) == pytest.approx((GRID.x_min, GRID.y_min))
  h, valid, conf = rasterize_view(m.snapshot, m.cfg, spec, 1.3, frame, base)
  assert np.array_equal(valid, local.valid) and valid.any() and (~valid).any()
  np.testing.assert_allclose(h[valid], local.height[valid] + 0.02, atol=1e-6)
  assert np.isnan(h[~valid]).all()
  np.testing.assert_allclose(conf, np.where(local.valid, local.info["confidence"], 0.0), atol=1e-7)


def test_view_raster_of_a_large_grid_reads_floor_and_step():
  v = ViewGrid.of_extent(4.0, 4.0)
  m = fused_map(RollingMapCfg(snapshot_radius=v.snapshot_radius()))
  spec = v.placed(0.0, 0.0)
  h, valid, _ = rasterize_view(m.snapshot, m.cfg, spec, 1.3, FootFrame(0.0, 0.0, 0.0, 0.0), np.array([0, 0, 0.78]))
  xy = spec.centers_xy()
  r = np.hypot(xy[..., 0], xy[..., 1])
  inside = valid & (r < 1.9)
  assert inside.sum() > 0.9 * (r < 1.9).sum()  # nearly every cell of the 2 m disc of points
  floor = inside & (xy[..., 0] < 0.3)
  step = inside & (xy[..., 0] > 0.5)
  assert np.abs(h[floor]).max() < 1e-3 and np.abs(h[step] - 0.15).max() < 1e-3
  assert not valid[r > 2.9].any()  # no points out there


def test_policy_cells_follow_the_heading():
  spec = ViewGrid.of_extent(4.0, 4.0).placed(1.0, 2.0)
  frame = FootFrame(1.0, 2.0, 0.0, math.pi / 2)  # facing +y of the odometry frame
  i, j, inside = policy_cells(spec, frame)
  xy = spec.centers_xy()
  dx, dy = xy[..., 0] - 1.0, xy[..., 1] - 2.0
  # the policy's x (forward, 1.4 m) runs along the odometry's +y, its y (left) along -x
  assert np.array_equal(inside, (np.abs(dy) < 0.7) & (np.abs(dx) < 0.5))
  k = np.argwhere(inside)[0]
  assert GRID.x_centers()[i[tuple(k)]] == pytest.approx(dy[tuple(k)], abs=0.0251)
  assert GRID.y_centers()[j[tuple(k)]] == pytest.approx(-dx[tuple(k)], abs=0.0251)
  vals = np.arange(GRID.nx * GRID.ny, dtype=np.float32).reshape(GRID.shape)
  out = policy_layer(vals, (i, j, inside))
  assert np.isnan(out[~inside]).all() and np.array_equal(out[inside], vals[i[inside], j[inside]])
  keep = np.zeros(GRID.shape, bool)
  assert np.isnan(policy_layer(vals, (i, j, inside), keep)).all()


def test_layers_with_and_without_egau():
  spec = ViewGrid.of_extent(2.0, 2.0).placed(0.0, 0.0)
  frame = FootFrame(0.0, 0.0, 0.1, 0.0)
  h = np.full(spec.shape, np.nan, np.float32)
  h[:5] = 0.2
  raw = (h, np.isfinite(h), np.where(np.isfinite(h), 0.5, 0.0).astype(np.float32))
  assert list(map_layers(raw, None, frame, None)) == list(RAW_LAYERS)
  cells = policy_cells(spec, frame)
  rec_h = np.full(GRID.shape, 0.05, np.float32)
  edge = np.full(GRID.shape, 0.7, np.float32)
  lay = map_layers(raw, (rec_h, np.zeros(GRID.shape, bool), edge, True), frame, cells)
  assert list(lay) == list(LAYERS)
  win = cells[2]
  assert np.allclose(lay["elevation"][win], 0.15) and np.isnan(lay["elevation"][~win]).all()  # + support z
  assert np.allclose(lay["edge"][win], 0.7) and np.isnan(lay["edge"][~win]).all()
  assert np.array_equal(lay["valid"], np.isfinite(h).astype(np.float32)) and lay["elevation_raw"] is h
  invalid = np.ones(GRID.shape, bool)
  invalid[10:] = False  # the guardrails fell back: the raw map, NaN where it holds nothing, no edge
  fb = map_layers(raw, (rec_h, invalid, np.zeros(GRID.shape, np.float32), False), frame, cells)
  i, j, _ = cells
  assert np.isnan(fb["edge"]).all()
  assert np.array_equal(np.isfinite(fb["elevation"]), win & ~invalid[i, j])


# ------------------------------------------------------------------------------------------ the messages
def layers_example(spec):
  rng = np.random.default_rng(1)
  h = rng.normal(0, 0.05, spec.shape).astype(np.float32)
  h[rng.random(spec.shape) < 0.3] = np.nan
  e = np.full(spec.shape, np.nan, np.float32)
  e[10:20, 5:15] = 0.1
  edge = np.where(np.isfinite(e), 0.25, np.nan).astype(np.float32)
  return {"elevation": e, "elevation_raw": h, "valid": np.isfinite(h).astype(np.float32),
          "confidence": np.where(np.isfinite(h), 0.9, 0.0).astype(np.float32), "edge": edge}


def test_points_are_the_cells_with_a_height_and_every_field_finite():
  spec = ViewGrid.of_extent(2.0, 1.5).placed(0.4, -0.3)
  lay = layers_example(spec)
  pts = map_points(spec, lay)
  has = np.isfinite(lay["elevation"]) | np.isfinite(lay["elevation_raw"])
  assert pts.shape == (has.sum(), len(POINT_FIELDS)) and np.isfinite(pts).all()
  t, frame, f = decode_map_points(encode_map_points(12.5, "odom", pts))
  assert (t, frame, tuple(f)) == (12.5, "odom", POINT_FIELDS)
  xy = spec.centers_xy()[has]
  np.testing.assert_allclose(np.column_stack([f["x"], f["y"]]), xy, atol=1e-6)
  z_want = np.where(np.isfinite(lay["elevation"]), lay["elevation"], lay["elevation_raw"])[has]
  np.testing.assert_allclose(f["z"], z_want)
  assert set(np.unique(f["measured"])) <= {0.0, 1.0} and f["edge"].max() == pytest.approx(0.25)
  raw = rm.decode_pointcloud2(encode_map_points(1.0, "odom", pts))  # any PointCloud2 reader takes it
  np.testing.assert_allclose(raw.points, pts[:, :3])


def test_grid_map_sample_places_each_cell_where_the_grid_does():
  from omnistair.dds.map_server import MapServeCfg, grid_map_codec

  codec = grid_map_codec()
  assert codec is not None
  from omnistair.io.grid_map import decode_grid_map, grid_map_cells_to_xyz

  msg_type, encode, _, _ = codec
  spec = ViewGrid.of_extent(2.0, 1.5).placed(0.4, -0.3)
  lay = layers_example(spec)
  raw = encode(msg_type(3.25, "odom", spec.resolution, 2.0, 1.5, grid_center(spec), layers=lay))
  m = decode_grid_map(raw)
  assert (m.stamp, m.frame_id, m.quat_wxyz, list(m.layers)) == (3.25, "odom", (1.0, 0.0, 0.0, 0.0), list(LAYERS))
  for k, a in lay.items():
    np.testing.assert_array_equal(m.layers[k], a)
  xyz = grid_map_cells_to_xyz(m, "elevation_raw")  # where grid_map (and its RViz plugin) puts the cells
  fin = np.isfinite(lay["elevation_raw"])
  np.testing.assert_allclose(xyz[:, :2], spec.centers_xy()[fin], atol=1e-9)
  assert MapServeCfg().extent == POLICY_EXTENT


# ------------------------------------------------------------------------------------------ the node in-process
class Feeder:
  """A base standing at (0.3, -0.2, 0.78), heading ``yaw``, seeing a floor with a step (sensor at the base,
  identity extrinsic): odometry at 100 Hz, clouds at 10 Hz, and the bad inputs asked for."""

  def __init__(self, node: Node, yaw: float = 0.3, cloud_type: str = "pointcloud2"):
    self.livox = cloud_type == "livox"
    self.w_odom = node.writer(rm.ros_topic("/dlio/odom_node/odom"), rm.Odometry_)
    self.w_cloud = node.writer(rm.ros_topic("/livox/lidar"), rm.CustomMsg_ if self.livox else rm.PointCloud2_, depth=10)
    self.pos, self.quat = np.array([0.3, -0.2, 0.78]), yaw_to_quat(yaw)
    self.odometry_on = True
    self.sent = {"odometry": 0, "clouds": 0}
    self.faults: list[np.ndarray] = []

  def cloud_points(self, k: int) -> np.ndarray:
    pts = floor_and_step(seed=k, step_x=0.7)  # odometry frame, around the base
    pts[:, :2] += self.pos[:2]
    return ((pts - self.pos) @ quat_to_mat(self.quat)).astype(np.float32)  # in the base = sensor frame

  def run(self, stop: threading.Event) -> None:
    k = 0
    while not stop.is_set():
      now = time.time()
      if self.odometry_on:
        write_raw(self.w_odom, rm.encode_odometry(now, self.pos, self.quat))
        self.sent["odometry"] += 1
      if k % 10 == 0:
        pts = self.faults.pop(0) if self.faults else self.cloud_points(k)
        write_raw(self.w_cloud, livox.encode_cdr(now, "livox_frame", pts) if self.livox else
                  rm.encode_pointcloud2(now, pts))
        self.sent["clouds"] += 1
      k += 1
      time.sleep(0.01)


def wait_for(cond, timeout: float) -> bool:
  t0 = time.time()
  while not cond() and time.time() - t0 < timeout:
    time.sleep(0.02)
  return cond()


@pytest.mark.parametrize("extent,cloud_type", [(POLICY_EXTENT, "pointcloud2"), ((3.0, 2.0), "pointcloud2"),
                                              (POLICY_EXTENT, "livox")])
def test_server_publishes_maps_of_the_odometry_frame_and_counts_bad_input(domain_id, tmp_path, extent, cloud_type):
  from omnistair.dds.grid_map_msgs import GridMap_
  from omnistair.dds.map_server import MapServeCfg, MapServer, MapTopics
  from omnistair.dds.wire_topics import WireTopics
  from omnistair.io.grid_map import decode_grid_map

  d = domain_id + 7 + int(extent[0]) + 3 * (cloud_type == "livox")
  pub, sub = Node(DdsCfg(d)), Node(DdsCfg(d))
  feeder = Feeder(pub, cloud_type=cloud_type)
  r_map = sub.reader(rm.ros_topic("/omnistair/elevation_map"), GridMap_, depth=400, wait=False)
  r_pts = sub.reader(rm.ros_topic("/omnistair/elevation_map/points"), rm.PointCloud2_, depth=400, wait=False)
  cfg = MapServeCfg(seconds=6.0, extent=extent, max_cloud_points=50000)
  server = MapServer(DdsCfg(d), WireTopics(cloud_type=cloud_type), MapTopics(), cfg,
                     extrinsic=(np.zeros(3), np.eye(3)), record=tmp_path / "bag")
  res = {}
  stop = threading.Event()
  t_feed = threading.Thread(target=feeder.run, args=(stop,), daemon=True)
  t_srv = threading.Thread(target=lambda: res.update(server.run()), daemon=True)
  t_srv.start()
  assert wait_for(lambda: matched_writers(r_map) and matched_readers(feeder.w_cloud), 10)
  t_feed.start()
  maps, pts = [], []
  t0 = time.time()
  faults_sent = False
  while t_srv.is_alive() and time.time() - t0 < 60:
    maps += [decode_grid_map(raw) for raw, _ in take_raw(r_map, 400)]
    pts += [decode_map_points(raw) for raw, _ in take_raw(r_pts, 400)]
    if not faults_sent and time.time() - t0 > 2.0:  # a cloud over the limit, a NaN cloud, then no odometry
      feeder.faults += [np.zeros((60000, 3), np.float32), np.full((500, 3), np.nan, np.float32)]
      faults_sent = True
    if time.time() - t0 > 4.5:
      feeder.odometry_on = False
    time.sleep(0.02)
  stop.set()
  t_srv.join(10)
  maps += [decode_grid_map(raw) for raw, _ in take_raw(r_map, 400)]
  assert res and res["error"] is None and res["last_error"] is None, res
  n = res["maps_published"]
  assert n >= 100 and len(maps) >= 0.9 * n and len(pts) >= 0.9 * n
  # every map: the odometry frame, the grid around the base, stamped with an odometry time
  lx, ly = extent
  for m in maps:
    assert m.frame_id == "odom" and (m.length_x, m.length_y) == pytest.approx((lx, ly))
    assert abs(m.center[0] - 0.3) <= 0.025 + 1e-9 and abs(m.center[1] + 0.2) <= 0.025 + 1e-9
    assert list(m.layers) == list(LAYERS)
  stamps = np.array([m.stamp for m in maps])
  assert np.all(np.diff(stamps) >= 0)
  # the floor reads 0, the step 0.15 (raw); EGAU's layer covers the policy's window only
  last = maps[-1]
  spec = ViewGrid.of_extent(lx, ly).placed(0.3, -0.2)
  xy = spec.centers_xy()
  raw = last.layers["elevation_raw"]
  fx = (xy[..., 0] - 0.3) * math.cos(0.3) + (xy[..., 1] + 0.2) * math.sin(0.3)
  fy = -(xy[..., 0] - 0.3) * math.sin(0.3) + (xy[..., 1] + 0.2) * math.cos(0.3)
  floor, step = np.isfinite(raw) & (xy[..., 0] - 0.3 < 0.6), np.isfinite(raw) & (xy[..., 0] - 0.3 > 0.8)
  assert floor.sum() > 50 and np.abs(raw[floor]).max() < 0.01
  if step.any():
    assert np.abs(raw[step] - 0.15).max() < 0.01
  window = (np.abs(fx) < 0.7 - 0.03) & (np.abs(fy) < 0.5 - 0.03)
  e = last.layers["elevation"]
  assert np.isfinite(e[window]).all() and np.isnan(e[(np.abs(fx) > 0.73) | (np.abs(fy) > 0.53)]).all()
  flat = window & (xy[..., 0] - 0.3 < 0.5)
  assert np.abs(e[flat]).max() < 0.05  # EGAU's floor, within its bound of the measured heights
  assert res["guardrails"]["frames"] == n and res["guardrails"]["fallbacks"] < n
  # bad input counted; the stopped odometry ended the maps
  d_ = res["drops"]
  assert d_["clouds_oversize"] == 1 and d_["clouds_empty"] == 1 and d_["cloud_points_nonfinite"] == 500
  assert d_["ticks_odometry_stale"] > 20 and d_["tick_errors"] == 0
  lat = res["latency_ms"]
  assert lat["cloud_arrival_to_map"]["n"] >= 20 and lat["extraction_to_publication"]["n"] == n
  # the bag holds what was published
  rec = res["record"]
  assert rec["errors"] == 0 and rec["dropped"] == 0 and rec["topics"] == {"/omnistair/elevation_map": n,
                                                                          "/omnistair/elevation_map/points": n}
  from omnistair.io.bag import open_storage

  with open_storage(tmp_path / "bag") as bag:
    got = [decode_grid_map(bytes(raw)) for _, _, raw in bag.messages(["/omnistair/elevation_map"])]
  assert len(got) == n and got[-1].stamp == pytest.approx(maps[-1].stamp)


def test_raw_maps_have_no_egau_layers(domain_id):
  """--maps raw: no EGAU; ``elevation`` is the raw map; the map built at a pose holds the fused clouds."""
  from omnistair.dds.map_server import MapServeCfg, MapServer
  from omnistair.deploy.messages import Cloud

  server = MapServer(DdsCfg(domain_id + 20), cfg=MapServeCfg(extent=(2.0, 2.0)), maps="raw",
                     extrinsic=(np.zeros(3), np.eye(3)))
  try:
    pos, quat = np.array([0.0, 0.0, 0.78]), yaw_to_quat(0.0)
    server.odometry.add(1.0, pos, quat)
    server.odometry.add(1.2, pos, quat)
    assert server.perception.add_cloud(Cloud(1.1, floor_and_step() - pos, np.zeros(3), np.eye(3))) == "queued"
    assert server.perception.fusion.wait_idle()
    spec, layers, times = server.build(1.2, pos, quat)
  finally:
    server.perception.close()
  assert server.recon is None and list(layers) == list(RAW_LAYERS) and layers["elevation"] is layers["elevation_raw"]
  h = layers["elevation_raw"]
  assert np.isfinite(h).mean() > 0.9 and np.nanmax(np.abs(h[spec.centers_xy()[..., 0] < 0.3])) < 1e-3
  assert set(times) == {"extraction", "view"}
  grid, points = server.encode(1.2, spec, layers)
  from omnistair.io.grid_map import decode_grid_map

  assert list(decode_grid_map(grid).layers) == list(RAW_LAYERS) and decode_map_points(points)[2]["edge"].max() == 0


# ------------------------------------------------------------------------------------------ the CLI
@pytest.mark.parametrize("args,words", [
  (("--extent", "1.43", "1.0"), "--extent: the map's length x must be a whole number"),
  (("--extent", "6", "6"), "must lie within the rolling map's 8 m window"),
  (("--rate-hz", "0"), "--rate-hz must be > 0"),
  (("--maps", "raw", "--recon-model", "x.onnx"), "--recon-model is used by --maps egau only"),
  (("--map-topic", "a b"), "--map-topic must be a topic name"),
  (("--max-cloud-points", "0"), "--max-cloud-points must be > 0"),
])
def test_cli_user_errors_are_one_line(args, words):
  r = subprocess.run([*CLI, "map", "serve", *args], capture_output=True, text=True, timeout=60)
  assert r.returncode == 2 and r.stdout == "", r.stderr
  lines = r.stderr.strip().splitlines()
  assert len(lines) == 1 and lines[0].startswith("omnistair map serve: error: ") and words in lines[0], r.stderr


def test_cli_refuses_an_existing_record_folder(tmp_path):
  r = subprocess.run([*CLI, "map", "serve", "--record", str(tmp_path)], capture_output=True, text=True, timeout=60)
  assert r.returncode == 2 and "exists; choose a new folder" in r.stderr


def test_cli_defaults_are_the_servers():
  from omnistair.cli import map_serve
  from omnistair.dds import map_server

  assert (map_serve.MAP_TOPIC, map_serve.POINTS_TOPIC) == (map_server.MAP_TOPIC, map_server.POINTS_TOPIC)
  assert map_server.keep_freed_memory() in (True, False)
