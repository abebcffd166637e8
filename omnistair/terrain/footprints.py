"""Where structures stand on the walkable surface: handrail posts, table legs and door-frame posts.

A structure is never ground truth (:mod:`omnistair.terrain.spec`), so the cells under a post read as
floor there. But a cell a standing part occupies holds the part: a 2.5D map that reads it high reads the
part, which no foot can step into. :func:`standing_parts` is the one place that says where the parts
are (the MuJoCo scene builds its post and leg geoms from it, ``omnistair.sim.scene``) and
:func:`cells_on_parts` which grid cells they occupy (``omnistair eval mapping``'s clear-floor figures
leave those cells out).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from omnistair.terrain.heights import height_at, local_to_world
from omnistair.terrain.spec import DoorFrame, Feature, Handrail, Table, TerrainSpec


@dataclass(frozen=True)
class StandingPart:
  """A vertical part of a structure from the walkable surface (``bottom``) up to ``top`` (m): a cylinder of
  ``radius`` (a handrail post) or, with ``radius`` None, a box of half sides ``half`` turned by ``yaw``."""

  name: str
  x: float
  y: float
  bottom: float
  top: float
  radius: float | None = None
  half: tuple[float, float] = (0.0, 0.0)
  yaw: float = 0.0


def standing_parts(f: Feature, walkable: TerrainSpec) -> list[StandingPart]:
  """The parts of structure ``f`` that stand on ``walkable``'s surface: a handrail's posts (those whose
  rail lies above the surface), a table's four legs (up to the underside of its top), a door frame's two
  posts (up to its lintel); none for slabs, overhead flights and walkable features."""
  if isinstance(f, Handrail):
    xy = f.post_xy()  # [P, 2]
    floor = height_at(walkable, xy[:, 0], xy[:, 1])  # [P]
    top = f.z_at(np.linspace(0.0, 1.0, len(xy)))  # [P]
    return [StandingPart(f"post{k}", float(xy[k, 0]), float(xy[k, 1]), float(floor[k]), float(top[k]), f.radius)
            for k in range(len(xy)) if top[k] > floor[k]]
  if isinstance(f, Table):
    floor = float(height_at(walkable, np.array(f.center[0]), np.array(f.center[1])))
    under_top = floor + f.height - f.thickness
    out = []
    for k, (su, sv) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
      x, y = local_to_world(f.center, f.yaw, su * (f.size[0] - f.leg_size) / 2, sv * (f.size[1] - f.leg_size) / 2)
      out.append(StandingPart(f"leg{k}", x, y, floor, under_top, None, (f.leg_size / 2, f.leg_size / 2), f.yaw))
    return out
  if isinstance(f, DoorFrame):
    floor = float(height_at(walkable, np.array(f.center[0]), np.array(f.center[1])))
    half = f.thickness / 2
    out = []
    for k, side in enumerate((1, -1)):
      x, y = local_to_world(f.center, f.yaw, 0.0, side * (f.width / 2 + half))
      out.append(StandingPart(f"post{k}", x, y, floor, floor + f.height, None, (half, half), f.yaw))
    return out
  return []


def all_standing_parts(spec: TerrainSpec) -> list[StandingPart]:
  """:func:`standing_parts` of every structure of ``spec``, on its walkable surface."""
  walkable = TerrainSpec(tuple(spec.walkable()), spec.name)
  return [p for f in spec.structures() for p in standing_parts(f, walkable)]


def cells_on_parts(parts: list[StandingPart], world_xy: np.ndarray, cell_yaw: float, half_cell: float) -> np.ndarray:
  """Which square cells (centres ``world_xy`` [..., 2], side 2 ``half_cell``, turned by ``cell_yaw``) a
  standing part's footprint overlaps (a shared boundary alone is no overlap). bool [...]"""
  out = np.zeros(world_xy.shape[:-1], bool)
  c, s = math.cos(cell_yaw), math.sin(cell_yaw)
  for p in parts:
    dx, dy = p.x - world_xy[..., 0], p.y - world_xy[..., 1]  # the part's centre from each cell's, world
    u, v = c * dx + s * dy, -s * dx + c * dy  # ... in the cells' axes
    if p.radius is not None:  # a disc: its centre's distance to the nearest point of the square
      nu, nv = u - np.clip(u, -half_cell, half_cell), v - np.clip(v, -half_cell, half_cell)
      out |= nu * nu + nv * nv < p.radius * p.radius
      continue
    # two rectangles overlap unless one of their four edge directions separates them
    pc, ps = math.cos(p.yaw - cell_yaw), math.sin(p.yaw - cell_yaw)  # the part's axes in the cells' axes
    hx, hy = p.half
    ext_u = half_cell + hx * abs(pc) + hy * abs(ps)  # along the cells' u: both half extents
    ext_v = half_cell + hx * abs(ps) + hy * abs(pc)
    ext_a = hx + half_cell * (abs(pc) + abs(ps))  # along the part's own axes
    ext_b = hy + half_cell * (abs(ps) + abs(pc))
    a, b = pc * u + ps * v, -ps * u + pc * v
    out |= (np.abs(u) < ext_u) & (np.abs(v) < ext_v) & (np.abs(a) < ext_a) & (np.abs(b) < ext_b)
  return out
