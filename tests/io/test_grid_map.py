"""grid_map_msgs/msg/GridMap: the numpy codec against rosbags (with the tests' own .msg copy in
tests/data/grid_map_msgs), grid_map's index convention worked out by hand, and bags of GridMaps."""

from pathlib import Path

import numpy as np
import pytest

from omnistair.io.grid_map import (GRID_MAP_MSGTYPE, GridMapMsg, decode_grid_map, encode_grid_map,
                                   grid_map_cells_to_xyz, grid_map_msg_definitions)
from omnistair.io.ros2 import BagWriter, typestore, xyz_to_pointcloud2

MSG_DIR = Path(__file__).resolve().parents[1] / "data" / "grid_map_msgs"


def own_typestore():
  """A fresh ROS 2 Humble type store with GridMap from the tests' .msg files (not omnistair's copy)."""
  from rosbags.typesys import Stores, get_types_from_msg, get_typestore

  store = get_typestore(Stores.ROS2_HUMBLE)
  types = {}
  for name in ("GridMapInfo", "GridMap"):
    types.update(get_types_from_msg((MSG_DIR / f"{name}.msg").read_text(), f"grid_map_msgs/msg/{name}"))
  store.register(types)
  return store


@pytest.fixture(scope="module")
def store():
  return own_typestore()


def a_map(stamp=12.5, seed=0) -> GridMapMsg:
  rng = np.random.default_rng(seed)
  h = rng.normal(size=(10, 6)).astype(np.float32)
  h[3, 2] = np.nan
  return GridMapMsg(stamp, "odom", 0.1, 1.0, 0.6, (2.0, -1.0, 0.3),
                    layers={"elevation": h, "variance": np.abs(h) * 0.01}, basic_layers=("elevation",))


def ros_msg(store, m: GridMapMsg, start=(0, 0), row_major=False, layers=None):
  """A GridMap message object built as grid_map_ros does from grid_map's own matrix ``M`` of each layer (its
  index (0, 0) at the max-x, max-y corner), stored in a circular buffer starting at ``start``."""
  t = store.types
  nx, ny = m.shape
  sec, nsec = int(m.stamp // 1), int(round((m.stamp % 1) * 1e9))
  arrays = []
  for a in (layers or m.layers).values():
    gm = np.asarray(a)[::-1, ::-1]  # unwrapped grid_map matrix
    buf = np.empty_like(gm)
    for r in range(nx):
      for c in range(ny):
        buf[(r + start[0]) % nx, (c + start[1]) % ny] = gm[r, c]
    d = t["std_msgs/msg/MultiArrayDimension"]
    if row_major:
      dims = [d(label="row_index", size=nx, stride=nx * ny), d(label="column_index", size=ny, stride=ny)]
      data = buf.ravel(order="C")
    else:
      dims = [d(label="column_index", size=ny, stride=nx * ny), d(label="row_index", size=nx, stride=nx)]
      data = buf.ravel(order="F")
    arrays.append(t["std_msgs/msg/Float32MultiArray"](
      layout=t["std_msgs/msg/MultiArrayLayout"](dim=dims, data_offset=0), data=data.astype(np.float32)))
  g = "geometry_msgs/msg/"
  w, x, y, z = m.quat_wxyz
  pose = t[g + "Pose"](position=t[g + "Point"](x=m.center[0], y=m.center[1], z=m.center[2]),
                       orientation=t[g + "Quaternion"](x=x, y=y, z=z, w=w))
  return t[GRID_MAP_MSGTYPE](
    header=t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec),
                                    frame_id=m.frame_id),
    info=t["grid_map_msgs/msg/GridMapInfo"](resolution=m.resolution, length_x=m.length_x, length_y=m.length_y,
                                            pose=pose),
    layers=list(layers or m.layers), basic_layers=list(m.basic_layers), data=arrays,
    outer_start_index=start[0], inner_start_index=start[1])


def assert_same(a: GridMapMsg, b: GridMapMsg):
  assert (a.stamp, a.frame_id, a.resolution, a.length_x, a.length_y) == (b.stamp, b.frame_id, b.resolution,
                                                                          b.length_x, b.length_y)
  assert tuple(a.center) == tuple(b.center) and tuple(a.quat_wxyz) == tuple(b.quat_wxyz)
  assert list(a.layers) == list(b.layers) and tuple(a.basic_layers) == tuple(b.basic_layers)
  for k in a.layers:
    assert a.layers[k].dtype == np.float32 and a.layers[k].shape == b.layers[k].shape
    np.testing.assert_array_equal(a.layers[k], b.layers[k])


def test_packaged_definitions_equal_the_tests_copy():
  from rosbags.typesys import get_types_from_msg

  ours = {}
  for name, text in grid_map_msg_definitions().items():
    ours.update(get_types_from_msg(text, name))
  theirs = {}
  for name in ("GridMapInfo", "GridMap"):
    theirs.update(get_types_from_msg((MSG_DIR / f"{name}.msg").read_text(), f"grid_map_msgs/msg/{name}"))
  assert ours == theirs
  assert GRID_MAP_MSGTYPE in typestore().types  # omnistair's ROS 2 store has it (the bag writer's)


def test_one_raised_cell_lands_where_grid_map_puts_it(store):
  """grid_map_core: position = centre + (length / 2 - res / 2) - res * (unwrapped index); the data of a layer
  column-major over grid_map's (row, column) matrix. Worked out here from the message, not by the codec."""
  res, lx, ly, cx, cy = 0.1, 1.0, 0.6, 2.0, -1.0
  x0, y0 = 2.35, -0.85  # a cell centre: i = 8 of 10 along x, j = 4 of 6 along y
  h = np.full((10, 6), np.nan, np.float32)
  h[8, 4] = 0.25
  m = GridMapMsg(1.0, "odom", res, lx, ly, (cx, cy, 0.0), layers={"elevation": h})
  msg = store.deserialize_cdr(encode_grid_map(m, pad_to=1), GRID_MAP_MSGTYPE)
  arr = msg.data[0]
  (l0, s0, st0), (l1, s1, st1) = [(d.label, d.size, d.stride) for d in arr.layout.dim]
  assert (l0, s0, st0, l1, s1, st1) == ("column_index", 6, 60, "row_index", 10, 10) and arr.layout.data_offset == 0
  (k,) = np.flatnonzero(np.isfinite(arr.data))
  rows = s1
  r, c = k % rows, k // rows  # column-major: data[c * rows + r]
  start_r, start_c = msg.outer_start_index, msg.inner_start_index
  r, c = (r - start_r) % rows, (c - start_c) % s0
  x = msg.info.pose.position.x + lx / 2 - res / 2 - res * r
  y = msg.info.pose.position.y + ly / 2 - res / 2 - res * c
  assert (r, c) == (1, 1)  # index (0, 0) is the max-x, max-y corner: one cell in from it both ways
  assert (x, y) == pytest.approx((x0, y0)) and arr.data[k] == np.float32(0.25)
  assert grid_map_cells_to_xyz(m, "elevation") == pytest.approx(np.array([[x0, y0, 0.25]]))
  assert m.x_centers()[8] == pytest.approx(x0) and m.y_centers()[4] == pytest.approx(y0)


# grid_map_core's own unit tests (GridMapMathTest.cpp, PositionFromIndex.Simple and .CircularBuffer): map length,
# centre, resolution, buffer start index, and buffer index -> cell centre minus the map centre
GRID_MAP_CASES = [((3.0, 2.0), (-1.0, 2.0), 1.0, (0, 0), [((0, 0), (1.0, 0.5)), ((1, 0), (0.0, 0.5)),
                                                           ((1, 1), (0.0, -0.5)), ((2, 1), (-1.0, -0.5))]),
                  ((0.5, 0.4), (-0.1, 13.4), 0.1, (3, 1), [((3, 1), (0.2, 0.15)), ((4, 2), (0.1, 0.05)),
                                                           ((2, 0), (-0.2, -0.15)), ((0, 0), (0.0, -0.15)),
                                                           ((4, 3), (0.1, -0.05))])]


@pytest.mark.parametrize("length, centre, res, start, cells", GRID_MAP_CASES)
def test_grid_maps_unit_test_positions(store, length, centre, res, start, cells):
  """One value at a buffer index of grid_map's storage (column-major, ``data[c * rows + r]``) decodes to the cell
  centre grid_map's getPositionFromIndex gives that index."""
  nx, ny = round(length[0] / res), round(length[1] / res)
  base = ros_msg(store, GridMapMsg(0.0, "map", res, *length, (*centre, 0.0), layers={"e": np.zeros((nx, ny))}))
  base.outer_start_index, base.inner_start_index = start
  for (r, c), offset in cells:
    data = np.full(nx * ny, np.nan, np.float32)
    data[c * nx + r] = 7.0
    base.data[0].data = data
    d = decode_grid_map(store.serialize_cdr(base, GRID_MAP_MSGTYPE))
    xyz = grid_map_cells_to_xyz(d, "e")
    assert xyz == pytest.approx(np.array([[centre[0] + offset[0], centre[1] + offset[1], 7.0]])), (r, c)


@pytest.mark.parametrize("start, row_major", [((0, 0), False), ((3, 4), False), ((7, 1), True)])
def test_grid_maps_own_messages_decode_in_place(store, start, row_major):
  """Messages as grid_map sends them after moving its circular buffer (nonzero start index), and row-major."""
  m = a_map()
  raw = store.serialize_cdr(ros_msg(store, m, start, row_major), GRID_MAP_MSGTYPE)
  assert_same(decode_grid_map(raw), m)
  h = np.full((10, 6), np.nan, np.float32)
  h[2, 5] = 1.5  # x = 1.5 + 0.25, y = -1.3 + 0.55
  one = GridMapMsg(0.0, "odom", 0.1, 1.0, 0.6, (2.0, -1.0, 0.0), layers={"elevation": h})
  d = decode_grid_map(store.serialize_cdr(ros_msg(store, one, start, row_major), GRID_MAP_MSGTYPE))
  assert grid_map_cells_to_xyz(d, "elevation") == pytest.approx(np.array([[1.75, -0.75, 1.5]]))


def test_encode_equals_rosbags_byte_for_byte(store):
  m = a_map()
  m.quat_wxyz = (0.8, 0.0, 0.0, 0.6)
  ref = bytes(store.serialize_cdr(ros_msg(store, m), GRID_MAP_MSGTYPE))
  assert encode_grid_map(m, pad_to=1) == ref
  raw = encode_grid_map(m)
  assert len(raw) % 4 == 0 and raw[:len(ref)] == ref and not any(raw[len(ref):])
  assert_same(decode_grid_map(raw), m)
  back = store.deserialize_cdr(raw, GRID_MAP_MSGTYPE)
  assert (back.header.stamp.sec, back.header.stamp.nanosec, back.header.frame_id) == (12, 500000000, "odom")
  assert back.info.pose.orientation.w == 0.8 and back.info.pose.orientation.z == 0.6
  assert back.layers == ["elevation", "variance"] and back.basic_layers == ["elevation"]


def test_cells_to_xyz_skips_cells_without_a_value():
  m = a_map()
  xyz = grid_map_cells_to_xyz(m, "elevation")
  assert xyz.shape == (59, 3)
  h = m.layers["elevation"]
  xs, ys = 1.5 + 0.05 + 0.1 * np.arange(10), -1.3 + 0.05 + 0.1 * np.arange(6)
  want = np.array([[xs[i], ys[j], h[i, j]] for i in range(10) for j in range(6) if np.isfinite(h[i, j])])
  np.testing.assert_allclose(xyz, want, rtol=0, atol=1e-12)
  with pytest.raises(KeyError, match="no layer 'nope'"):
    grid_map_cells_to_xyz(m, "nope")


def test_bad_maps_and_bytes_are_value_errors(store):
  m = a_map()
  with pytest.raises(ValueError, match="is \\(6, 10\\), the map is \\(10, 6\\)"):
    encode_grid_map(GridMapMsg(0.0, "odom", 0.1, 1.0, 0.6, (0, 0, 0), layers={"e": np.zeros((6, 10))}))
  with pytest.raises(ValueError, match="whole number"):
    encode_grid_map(GridMapMsg(0.0, "odom", 0.1, 1.05, 0.6, (0, 0, 0)))
  with pytest.raises(ValueError, match="basic layers"):
    encode_grid_map(GridMapMsg(0.0, "odom", 0.1, 1.0, 0.6, (0, 0, 0), basic_layers=("e",)))
  raw = encode_grid_map(m)
  for cut in (3, 20, 100, len(raw) - 8):
    with pytest.raises(ValueError):
      decode_grid_map(raw[:cut])
  wrong = ros_msg(store, m)
  wrong.data[0].layout.dim[0].label = "x"
  with pytest.raises(ValueError, match="dimensions"):
    decode_grid_map(store.serialize_cdr(wrong, GRID_MAP_MSGTYPE))
  small = ros_msg(store, m)
  small.info.length_x = 0.5  # 5 x 6 cells by the info, 10 x 6 in the data
  with pytest.raises(ValueError, match="make 5 x 6"):
    decode_grid_map(store.serialize_cdr(small, GRID_MAP_MSGTYPE))


def test_a_bag_of_grid_maps_and_clouds_reads_back_with_rosbags(tmp_path, store):
  from rosbags.highlevel import AnyReader

  from omnistair.io.bag import open_storage

  maps = [a_map(stamp=10.0 + 0.2 * k, seed=k) for k in range(3)]
  pts = [np.random.default_rng(k).normal(size=(50, 3)).astype(np.float32) for k in range(3)]
  for storage in ("sqlite3", "mcap"):
    path = tmp_path / storage
    with BagWriter(path, {"/omnistair/elevation_map": GRID_MAP_MSGTYPE, "/livox/lidar": "sensor_msgs/msg/PointCloud2"},
                   storage=storage) as w:
      for m, p in zip(maps, pts):
        w.write("/livox/lidar", xyz_to_pointcloud2(p, m.stamp - 0.05, "mid360"), m.stamp - 0.05)
        w.write("/omnistair/elevation_map", encode_grid_map(m), m.stamp)  # a DDS sample, 4-byte padded
    got = {"/omnistair/elevation_map": [], "/livox/lidar": []}
    with AnyReader([path], default_typestore=store) as r:
      for conn, t_ns, raw in r.messages(connections=r.connections):
        got[conn.topic].append((t_ns, r.deserialize(raw, conn.msgtype)))
    assert [t for t, _ in got["/omnistair/elevation_map"]] == [round(m.stamp * 1e9) for m in maps]
    for m, (_, g) in zip(maps, got["/omnistair/elevation_map"]):
      assert g.header.stamp.sec + g.header.stamp.nanosec * 1e-9 == pytest.approx(m.stamp, abs=1e-9)
      assert (g.info.resolution, g.info.length_x, g.info.length_y) == (0.1, 1.0, 0.6)
      assert (g.info.pose.position.x, g.info.pose.position.y, g.info.pose.position.z) == m.center
      assert g.layers == list(m.layers) and g.basic_layers == ["elevation"]
      for arr, h in zip(g.data, m.layers.values()):
        np.testing.assert_array_equal(arr.data, h[::-1, ::-1].ravel(order="F"))
      assert_same(decode_grid_map(store.serialize_cdr(g, GRID_MAP_MSGTYPE)), m)
    for p, (_, c) in zip(pts, got["/livox/lidar"]):
      np.testing.assert_array_equal(np.frombuffer(c.data.tobytes(), "<f4").reshape(-1, 3), p)
    with open_storage(path) as bag:  # omnistair's reader: the samples as written
      assert bag.topics["/omnistair/elevation_map"].msgtype == GRID_MAP_MSGTYPE
      raws = [bytes(raw) for _, _, raw in bag.messages(["/omnistair/elevation_map"])]
    assert raws == [encode_grid_map(m) for m in maps]


def test_ros1_bags_refuse_grid_maps(tmp_path):
  with pytest.raises(ValueError, match="ROS 2 bags only"):
    BagWriter(tmp_path / "x.bag", {"/m": GRID_MAP_MSGTYPE}, storage="ros1")
