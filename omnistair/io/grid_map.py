"""``grid_map_msgs/msg/GridMap`` (ROS 2, ANYbotics grid_map): numpy codec of its CDR bytes and its .msg text.

The message (ROS 2 Humble and later; ROS 1's GridMapInfo carries the header instead)::

  std_msgs/Header header
  GridMapInfo info              # float64 resolution, length_x, length_y; geometry_msgs/Pose pose (the map centre)
  string[] layers
  string[] basic_layers
  std_msgs/Float32MultiArray[] data   # one per layer, in the order of ``layers``
  uint16 outer_start_index      # circular-buffer start along the rows
  uint16 inner_start_index      # ... along the columns

**Index convention.** :class:`GridMapMsg` holds each layer in omnistair's grid order (:mod:`omnistair.grid`):
``layer[i, j]`` of shape ``[nx, ny]`` (``nx = length_x / resolution``) is the cell centred at

  x = cx - length_x / 2 + (i + 0.5) * resolution,   y = cy - length_y / 2 + (j + 0.5) * resolution

(``(cx, cy)`` the pose position): ``i`` runs along +x, ``j`` along +y, ``[0, 0]`` is the min-x, min-y corner.

grid_map stores the other way round (grid_map_core ``GridMapMath``, ``getPositionFromIndex``): its
matrix ``M`` (Eigen, rows = size(0) along x, cols = size(1) along y) has its index ``(0, 0)`` at the
**max-x, max-y** corner, the row index running along -x and the column index along -y:

  x = cx + length_x / 2 - (r + 0.5) * resolution,   y = cy + length_y / 2 - (c + 0.5) * resolution

for the unwrapped index ``(r, c) = ((br - outer_start_index) mod nx, (bc - inner_start_index) mod ny)`` of
a buffer index ``(br, bc)``. So ``M = layer[::-1, ::-1]`` (start index 0). The layer goes out as Eigen's
default column-major storage (grid_map_ros ``matrixEigenCopyToMultiArrayMessage``): ``layout.dim[0]`` =
(label ``column_index``, size ny, stride nx * ny), ``dim[1]`` = (``row_index``, size nx, stride nx),
``data_offset`` 0, and ``data[c * nx + r] = M[r, c]``. Decoding also takes grid_map's row-major form
(``dim[0]`` labelled ``row_index``), a nonzero start index (the buffer is unrolled) and a ``data_offset``.

grid_map's converters and its RViz plugin place the map by the pose's x and y only: they ignore the
orientation and the position's z (a cell's height is its layer value in the header's frame). The encoder
writes what it is given; send the identity orientation. :func:`grid_map_cells_to_xyz` follows grid_map.

Samples are little-endian XCDR1 (:mod:`omnistair.io.cdr`); :func:`grid_map_msg_definitions` is the .msg text
for rosbags' type stores (:func:`register`). numpy and :mod:`omnistair.io.cdr` only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from omnistair.io.cdr import CdrReader, CdrWriter

GRID_MAP_MSGTYPE = "grid_map_msgs/msg/GridMap"
GRID_MAP_INFO_MSGTYPE = "grid_map_msgs/msg/GridMapInfo"
COLUMN_INDEX, ROW_INDEX = "column_index", "row_index"
"""grid_map's labels of the two ``Float32MultiArray`` dimensions."""
MAX_CELLS = 1 << 26
"""The most cells a decoded layer may have (a larger count is refused before the data is read)."""

_GRID_MAP_INFO_MSG = """\
# Resolution of the grid [m/cell].
float64 resolution

# Length in x-direction [m].
float64 length_x

# Length in y-direction [m].
float64 length_y

# Pose of the grid map center in the frame defined in `header` [m].
geometry_msgs/Pose pose
"""

_GRID_MAP_MSG = """\
# Header (time and frame)
std_msgs/Header header

# Grid map header
GridMapInfo info

# Grid map layer names.
string[] layers

# Grid map basic layer names (optional). The basic layers
# determine which layers from `layers` need to be valid
# in order for a cell of the grid map to be valid.
string[] basic_layers

# Grid map data.
std_msgs/Float32MultiArray[] data

# Row start index (default 0).
uint16 outer_start_index

# Column start index (default 0).
uint16 inner_start_index
"""


def grid_map_msg_definitions() -> dict[str, str]:
  """The .msg text of GridMapInfo and GridMap by ROS 2 type name (their other types are std_msgs' and
  geometry_msgs', which every ROS 2 type store has)."""
  return {GRID_MAP_INFO_MSGTYPE: _GRID_MAP_INFO_MSG, GRID_MAP_MSGTYPE: _GRID_MAP_MSG}


def register(store) -> None:
  """Add GridMapInfo and GridMap to a rosbags ROS 2 type store (no-op when it has them)."""
  if GRID_MAP_MSGTYPE in store.types:
    return
  from rosbags.typesys import get_types_from_msg

  types: dict = {}
  for name, text in grid_map_msg_definitions().items():
    types.update(get_types_from_msg(text, name))
  store.register(types)


@dataclass
class GridMapMsg:
  """One GridMap. ``layers`` in omnistair's order (see the module docstring): ``[nx, ny]`` float32, ``[i, j]``
  the cell at x = cx - length_x / 2 + (i + 0.5) res, y = cy - length_y / 2 + (j + 0.5) res; NaN: no value."""

  stamp: float  # header stamp (s)
  frame_id: str
  resolution: float  # m per cell
  length_x: float  # m
  length_y: float  # m
  center: tuple[float, float, float]  # pose position: the map's centre (grid_map reads x, y only)
  quat_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)  # pose orientation (ignored by grid_map)
  layers: dict[str, np.ndarray] = field(default_factory=dict)
  basic_layers: tuple[str, ...] = ()

  @property
  def shape(self) -> tuple[int, int]:
    """(nx, ny): cells along x and y (ValueError when a length is not a whole number of cells)."""
    return _cells(self.length_x, self.resolution, "length_x"), _cells(self.length_y, self.resolution, "length_y")

  def x_centers(self) -> np.ndarray:
    """x of the cell centres along i, [nx]."""
    return self.center[0] - 0.5 * self.length_x + (np.arange(self.shape[0]) + 0.5) * self.resolution

  def y_centers(self) -> np.ndarray:
    """y of the cell centres along j, [ny]."""
    return self.center[1] - 0.5 * self.length_y + (np.arange(self.shape[1]) + 0.5) * self.resolution


def _cells(length: float, resolution: float, what: str) -> int:
  if not (math.isfinite(resolution) and resolution > 0):
    raise ValueError(f"grid map resolution must be a positive number of metres, got {resolution}")
  n = round(length / resolution)
  if not math.isfinite(length) or n < 0 or abs(n * resolution - length) > 1e-6 * max(1.0, abs(length)):
    raise ValueError(f"grid map {what} {length} m is not a whole number of {resolution} m cells")
  return int(n)


def encode_grid_map(msg: GridMapMsg, pad_to: int = 4) -> bytes:
  """A serialized GridMap (start indices 0, column-major layers: what grid_map_ros sends), zero-padded to
  ``pad_to`` bytes (4: as a DDS DataWriter sends it; 1: as rosbags serializes it). ValueError when a layer
  is not ``[nx, ny]`` or a basic layer is not a layer."""
  nx, ny = msg.shape
  missing = [b for b in msg.basic_layers if b not in msg.layers]
  if missing:
    raise ValueError(f"basic layers {missing} are not among the layers {list(msg.layers)}")
  o = CdrWriter()
  o.stamp(msg.stamp)
  o.string(msg.frame_id)
  o.f64(float(msg.resolution), float(msg.length_x), float(msg.length_y))
  w, x, y, z = (float(v) for v in msg.quat_wxyz)
  o.f64(*(float(v) for v in msg.center), x, y, z, w)
  for names in (list(msg.layers), list(msg.basic_layers)):
    o.u32(len(names))
    for name in names:
      o.string(name)
  o.u32(len(msg.layers))
  for name, a in msg.layers.items():
    a = np.asarray(a)
    if a.shape != (nx, ny):
      raise ValueError(f"grid map layer {name!r} is {a.shape}, the map is {(nx, ny)} cells")
    o.u32(2)
    for label, size, stride in ((COLUMN_INDEX, ny, nx * ny), (ROW_INDEX, nx, nx)):
      o.string(label)
      o.u32(size)
      o.u32(stride)
    o.u32(0)  # data_offset
    o.u32(nx * ny)
    o.put(a[::-1, ::-1].astype("<f4").tobytes(order="F"), 4)  # grid_map's matrix, column-major
  o.pack("HH", 2, 0, 0)  # outer_start_index, inner_start_index
  return o.sample(pad_to)


def _layer(r: CdrReader, name: str) -> tuple[np.ndarray, bool]:
  """One Float32MultiArray as grid_map's buffer matrix [rows, cols] (start index not applied yet)."""
  dims = []
  for _ in range(r.u32()):
    if len(dims) == 2:
      raise ValueError(f"grid map layer {name!r} has more than 2 dimensions")
    label = r.string("replace")
    dims.append((label, r.u32(), r.u32()))
  offset = r.u32()
  if len(dims) != 2:
    raise ValueError(f"grid map layer {name!r} has {len(dims)} dimensions, not 2")
  labels = (dims[0][0], dims[1][0])
  if labels not in ((COLUMN_INDEX, ROW_INDEX), (ROW_INDEX, COLUMN_INDEX)):
    raise ValueError(f"grid map layer {name!r} has dimensions {list(labels)}, not grid_map's "
                     f"{[COLUMN_INDEX, ROW_INDEX]} (or the row-major order)")
  row_major = labels[0] == ROW_INDEX
  outer, inner = dims[0][1], dims[1][1]
  if outer * inner > MAX_CELLS:
    raise ValueError(f"grid map layer {name!r} of {outer} x {inner} cells (limit {MAX_CELLS})")
  n = r.u32()
  if n < offset + outer * inner:
    raise ValueError(f"grid map layer {name!r} holds {n} values, {outer} x {inner} from offset {offset} need more")
  data = np.frombuffer(r.take(4 * n, f"layer {name!r}"), r.order + "f4")[offset:offset + outer * inner]
  m = data.reshape(outer, inner)  # row-major: [rows, cols]; column-major: [cols, rows]
  return (m if row_major else m.T), row_major


def decode_grid_map(raw) -> GridMapMsg:
  """A serialized GridMap (little- or big-endian CDR, row- or column-major layers, any start index) with its
  layers in omnistair's order (float32 copies); ValueError naming the problem for bytes that are not one."""
  r = CdrReader.of_sample(raw, big_endian=True)
  stamp = r.stamp()
  frame = r.string("replace")
  res, lx, ly = r.f64(3)
  px, py, pz, qx, qy, qz, qw = r.f64(7)
  names = []
  for _ in range(2):
    count = r.u32()
    if count > r.end - r.pos:
      raise ValueError(f"grid map list of {count} names does not fit the sample")
    names.append([r.string("replace") for _ in range(count)])
  layers, basic = names
  count = r.u32()
  if count != len(layers):
    raise ValueError(f"grid map with {len(layers)} layer names and {count} data arrays")
  nx, ny = _cells(lx, res, "length_x"), _cells(ly, res, "length_y")
  mats = []
  for name in layers:
    m, _ = _layer(r, name)
    if m.shape != (nx, ny):
      raise ValueError(f"grid map layer {name!r} is {m.shape[0]} x {m.shape[1]} cells; length_x {lx} m and "
                       f"length_y {ly} m at {res} m make {nx} x {ny}")
    mats.append(m)
  outer_start, inner_start = r.unpack("HH", 4, 2)
  if (nx and outer_start >= nx) or (ny and inner_start >= ny):
    raise ValueError(f"grid map start index ({outer_start}, {inner_start}) outside its {nx} x {ny} cells")
  out = {}
  for name, m in zip(layers, mats):
    unwrapped = np.roll(m, (-outer_start, -inner_start), axis=(0, 1))  # [r, c] = buffer[(r + s0) % nx, ...]
    out[name] = np.ascontiguousarray(unwrapped[::-1, ::-1], dtype=np.float32)
  return GridMapMsg(stamp, frame, res, lx, ly, (px, py, pz), (qw, qx, qy, qz), out, tuple(basic))


def grid_map_cells_to_xyz(msg: GridMapMsg, layer: str) -> np.ndarray:
  """Centres of the cells of ``layer`` that hold a finite value, as grid_map places them (pose x, y; the
  value as z, in the header's frame), float64 [N, 3] in omnistair's cell order (i, then j)."""
  if layer not in msg.layers:
    raise KeyError(f"grid map has no layer {layer!r}; its layers are {list(msg.layers)}")
  h = np.asarray(msg.layers[layer])
  i, j = np.nonzero(np.isfinite(h))
  return np.column_stack([msg.x_centers()[i], msg.y_centers()[j], h[i, j].astype(np.float64)])
