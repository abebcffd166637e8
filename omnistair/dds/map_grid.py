"""The grid ``map serve`` publishes: aligned with the odometry frame's axes, centred on the base, its layers.

grid_map has no orientation (``grid_map_msgs/GridMap``'s ``info.pose.orientation`` is dropped by
``GridMapRosConverter::fromMessage`` and so by its RViz plugin), so the published grid cannot be the policy's
foot-frame grid, which turns with the robot's heading. It is a grid of ``resolution`` cells over
``length_x`` x ``length_y`` m in the odometry frame, centred on the base with its cell borders on the
``resolution`` lattice of the odometry frame (:meth:`ViewGrid.placed`): a cell stays where it is in the world as
the robot moves, as grid_map's own moving maps do. Its layers (heights are z in the odometry frame):

* ``elevation_raw``: the rolling map rasterized on this grid itself (:func:`rasterize_view`, the same kernel and
  cell statistic as the policy's extraction), NaN where nothing is measured;
* ``valid``: 1 where ``elevation_raw`` is measured, else 0;
* ``confidence``: the highest confidence ``exp(-age / tau)`` of the points in the cell (1 in the self-protection
  zone), 0 where there are none;
* ``elevation``: EGAU's reconstruction (through its guardrails) of the policy's 28 x 20 foot-frame map, each
  published cell taking the foot-frame cell that holds its centre (:func:`policy_cells`); NaN outside the
  policy's 1.4 m x 1.0 m window and, where the guardrails fell back to the raw map, in its unmeasured cells.
  Without EGAU (``--maps raw``) it is ``elevation_raw``;
* ``edge``: EGAU's edge probability in [0, 1] (its edge mask where > 0.5), as ``elevation``; NaN where EGAU did
  not run (fallback, or ``--maps raw``).

The rolling map keeps the points within ``snapshot_radius`` of the base for extraction (1.3 m, the policy's
window and a margin); a larger grid needs a larger radius (:meth:`ViewGrid.snapshot_radius`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from omnistair.grid import GRID, GridSpec
from omnistair.perception.frames import FootFrame
from omnistair.perception.rasterize import rasterize
from omnistair.perception.rolling_map import CELL_STATISTICS, MapSnapshot, RollingMapCfg

LAYERS = ("elevation", "elevation_raw", "valid", "confidence", "edge")
"""The layers of the published map, in the message's order."""
RAW_LAYERS = ("elevation", "elevation_raw", "valid", "confidence")
"""The layers without EGAU (``--maps raw``)."""
POLICY_EXTENT = (GRID.nx * GRID.resolution, GRID.ny * GRID.resolution)
"""The policy's map, 1.4 m x 1.0 m: the default extent."""


@dataclass(frozen=True)
class ViewGrid:
  """The size of the published grid (its place follows the base: :meth:`placed`)."""

  nx: int = GRID.nx
  ny: int = GRID.ny
  resolution: float = GRID.resolution

  @staticmethod
  def of_extent(length_x: float, length_y: float, resolution: float = GRID.resolution) -> "ViewGrid":
    """The grid of ``length_x`` x ``length_y`` m; ValueError unless both are whole multiples of ``resolution``."""
    out = []
    for name, v in (("length x", length_x), ("length y", length_y)):
      n = v / resolution if math.isfinite(v) else math.nan
      if not (n >= 1 and abs(n - round(n)) < 1e-6):
        raise ValueError(f"the map's {name} must be a whole number (>= 1) of {resolution:g} m cells, got {v!r} m")
      out.append(int(round(n)))
    return ViewGrid(out[0], out[1], resolution)

  @property
  def length(self) -> tuple[float, float]:
    """(length x, length y) in m, rounded to the nanometre (28 x 0.05 is 1.4, not 1.4000000000000001)."""
    return (round(self.nx * self.resolution, 9), round(self.ny * self.resolution, 9))

  @property
  def shape(self) -> tuple[int, int]:
    return (self.nx, self.ny)

  def snapshot_radius(self, margin: float = 0.1) -> float:
    """The rolling map's snapshot radius that covers this grid around the base (half its diagonal, one cell of
    snapping and ``margin``), at least the default's."""
    lx, ly = self.length
    need = 0.5 * math.hypot(lx, ly) + self.resolution + margin
    return max(RollingMapCfg().snapshot_radius, need)

  def placed(self, base_x: float, base_y: float) -> GridSpec:
    """The grid around a base at (``base_x``, ``base_y``) in the odometry frame: its lower corner on the lattice,
    its centre within half a cell of the base."""
    r = self.resolution
    lx, ly = self.length
    x_min = round((base_x - 0.5 * lx) / r) * r
    y_min = round((base_y - 0.5 * ly) / r) * r
    return GridSpec(self.nx, self.ny, r, x_min, y_min)


def grid_center(spec: GridSpec) -> tuple[float, float, float]:
  """The centre of a placed grid in the odometry frame (``info.pose.position`` of the GridMap)."""
  return (spec.x_min + 0.5 * spec.nx * spec.resolution, spec.y_min + 0.5 * spec.ny * spec.resolution, 0.0)


def rasterize_view(snap: MapSnapshot | None, cfg: RollingMapCfg, spec: GridSpec, t: float, frame: FootFrame,
                   base_pos: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
  """The rolling map's snapshot on a grid of the odometry frame at time ``t`` (confidence decay): (height [nx, ny]
  float32, z in the odometry frame, NaN where unmeasured; valid bool; confidence float32). The kernel and cell
  statistic of :meth:`RollingMap.extract`, with the foot frame ``frame`` turned to the odometry frame's axes:
  the protection zone lies under ``base_pos``, and the 'top' statistic's floating surfaces are judged from the
  robot's support (its flood starts under the base, at ``frame.z``), as in the policy's map."""
  if snap is None:
    nan = np.full(spec.shape, np.nan, np.float32)
    return nan, np.zeros(spec.shape, bool), np.zeros(spec.shape, np.float32)
  c = cfg
  height, invalid, conf, _ = rasterize(
    snap.xyz, snap.t_obs, snap.count, snap.protected, frame.x, frame.y, frame.z, 1.0, 0.0, float(t), c.tau,
    c.min_confidence, float(base_pos[0]), float(base_pos[1]), float(base_pos[2]), c.protect_radius, c.protect_depth,
    spec.nx, spec.ny, spec.resolution, spec.x_min - frame.x, spec.y_min - frame.y, c.max_points_per_cell,
    CELL_STATISTICS[c.cell_statistic], c.level_gap, 0.0 if c.floating_step is None else c.floating_step)
  valid = ~invalid
  h = np.where(valid, height + np.float32(frame.z), np.nan).astype(np.float32)
  return h, valid, np.where(valid, conf, 0.0).astype(np.float32)


def policy_cells(spec: GridSpec, frame: FootFrame, policy: GridSpec = GRID) -> tuple[np.ndarray, np.ndarray,
                                                                                     np.ndarray]:
  """For every cell of the published grid, the cell (i, j) of the policy's foot-frame grid that holds its centre,
  and whether there is one: ([nx, ny] int, [nx, ny] int, [nx, ny] bool)."""
  xy = spec.centers_xy()
  c, s = math.cos(frame.yaw), math.sin(frame.yaw)
  dx, dy = xy[..., 0] - frame.x, xy[..., 1] - frame.y
  return policy.cell_index(c * dx + s * dy, -s * dx + c * dy)


def policy_layer(values: np.ndarray, cells: tuple[np.ndarray, np.ndarray, np.ndarray],
                 keep: np.ndarray | None = None) -> np.ndarray:
  """A policy-grid array [28, 20] on the published grid: each cell the value of the policy cell holding its centre,
  NaN outside the policy's window and where ``keep`` [28, 20] is False."""
  i, j, inside = cells
  v = np.asarray(values, np.float32)[i, j]
  ok = inside if keep is None else inside & np.asarray(keep, bool)[i, j]
  return np.where(ok, v, np.nan).astype(np.float32)


def map_layers(raw: tuple[np.ndarray, np.ndarray, np.ndarray], recon: tuple[np.ndarray, np.ndarray, np.ndarray,
               bool] | None, frame: FootFrame, cells) -> dict[str, np.ndarray]:
  """The published layers (:data:`LAYERS`, or :data:`RAW_LAYERS` without ``recon``) of the view raster ``raw``
  (:func:`rasterize_view`) and EGAU's ``recon`` = (height [28, 20] in the foot frame, invalid, edge probability,
  whether the network ran), ``cells`` = :func:`policy_cells`."""
  h_raw, valid, conf = raw
  layers = {"elevation": h_raw, "elevation_raw": h_raw, "valid": valid.astype(np.float32), "confidence": conf}
  if recon is None:
    return layers
  height, invalid, edge, ran = recon
  layers["elevation"] = policy_layer(np.asarray(height, np.float32) + np.float32(frame.z), cells, ~np.asarray(invalid))
  if ran:
    layers["edge"] = policy_layer(edge, cells)
  else:
    layers["edge"] = np.full(h_raw.shape, np.nan, np.float32)
  return {k: layers[k] for k in LAYERS}
