"""The published map as a ``sensor_msgs/PointCloud2`` of cell centres, for RViz without the grid_map plugin.

One point per cell that has a height: at the cell's centre (odometry frame), ``z`` its ``elevation`` (EGAU) where
there is one, else its ``elevation_raw``; float32 fields ``x, y, z, confidence, edge, measured``: the cell's
confidence, EGAU's edge probability (0 where EGAU gave none) and 1 where the rolling map measured the cell (0
where the height is EGAU's alone). Every field is finite (RViz's intensity colouring takes the channel's minimum
and maximum, which one NaN would spoil). :func:`decode_map_points` reads it back (tests, tools).
"""

from __future__ import annotations

import numpy as np

from omnistair.grid import GridSpec
from omnistair.io.cdr import CdrReader, CdrWriter

POINT_FIELDS = ("x", "y", "z", "confidence", "edge", "measured")
"""The float32 fields of each point, in order."""
_FLOAT32 = 7


def map_points(spec: GridSpec, layers: dict[str, np.ndarray]) -> np.ndarray:
  """The points [N, len(POINT_FIELDS)] float32 of a published map's ``layers`` on its placed grid ``spec``."""
  z = layers["elevation"]
  raw = layers["elevation_raw"]
  z = np.where(np.isfinite(z), z, raw)
  has = np.isfinite(z)
  xy = spec.centers_xy()[has]
  edge = layers.get("edge")
  edge = np.zeros(z.shape, np.float32) if edge is None else np.nan_to_num(edge, nan=0.0)
  cols = (xy[:, 0], xy[:, 1], z[has], layers["confidence"][has], edge[has], np.isfinite(raw)[has])
  return np.column_stack([np.asarray(c, np.float32) for c in cols]) if xy.size else \
    np.zeros((0, len(POINT_FIELDS)), np.float32)


def encode_map_points(t: float, frame_id: str, points: np.ndarray) -> bytes:
  """A dense PointCloud2 of ``points`` [N, len(POINT_FIELDS)] float32 (one row of fields per point), padded as a
  DDS DataWriter sends it."""
  pts = np.ascontiguousarray(points, dtype="<f4").reshape(-1, len(POINT_FIELDS))
  step = 4 * len(POINT_FIELDS)
  o = CdrWriter()
  o.stamp(t)
  o.string(frame_id)
  o.u32(1)
  o.u32(pts.shape[0])
  o.u32(len(POINT_FIELDS))
  for i, k in enumerate(POINT_FIELDS):
    o.string(k)
    o.u32(4 * i)
    o.u8(_FLOAT32)
    o.u32(1)
  o.u8(0)  # little-endian
  o.u32(step)
  o.u32(step * pts.shape[0])
  o.u32(pts.nbytes)
  o.put(pts.tobytes())
  o.u8(1)  # is_dense: every field finite
  return o.sample()


def decode_map_points(raw) -> tuple[float, str, dict[str, np.ndarray]]:
  """(stamp, frame_id, {field: [N] float32}) of a PointCloud2 of float32 fields (tests, tools); ValueError for
  another layout."""
  r = CdrReader.of_sample(raw)
  t = r.stamp()
  frame = r.string("replace")
  n = r.u32() * r.u32()
  names = []
  for _ in range(r.u32()):
    name = r.string("replace")
    offset, datatype, _count = r.u32(), r.u8(), r.u32()
    if datatype != _FLOAT32 or offset != 4 * len(names):
      raise ValueError(f"field {name!r}: not a packed float32 field")
    names.append(name)
  if r.u8():
    raise ValueError("big-endian PointCloud2")
  step, _row = r.u32(), r.u32()
  size = r.u32()
  if step != 4 * len(names) or size != n * step:
    raise ValueError(f"{n} points of {step} bytes in {size} bytes")
  data = np.frombuffer(r.take(size), "<f4").reshape(n, len(names))
  return t, frame, {k: data[:, i].copy() for i, k in enumerate(names)}
