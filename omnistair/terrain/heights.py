"""Exact, vectorized height query h(x, y) of a terrain spec (numpy only).

h is the walkable surface: the ground plane and the top of every stairs, slope and box feature.
Structures (ceiling slabs, handrails, tables, door frames, overhead flights;
:func:`omnistair.terrain.spec.is_structure`) are not in it: the sensor sees them, nobody walks on
them, and a 2.5D terrain map must not hold them. Open and grated treads count with their top surface,
as solid ones.
"""

from __future__ import annotations

import math

import numpy as np

from omnistair.terrain.spec import Box, Feature, Slope, Stairs, TerrainSpec, is_structure


def _to_local(x: np.ndarray, y: np.ndarray, origin: tuple[float, float], yaw: float):
  c, s = math.cos(yaw), math.sin(yaw)
  dx, dy = x - origin[0], y - origin[1]
  return c * dx + s * dy, -s * dx + c * dy


def local_to_world(origin: tuple[float, float], yaw: float, u: float, v: float) -> tuple[float, float]:
  """World (x, y) of the point (u, v) of a feature's frame (origin ``origin``, heading ``yaw``)."""
  c, s = math.cos(yaw), math.sin(yaw)
  return origin[0] + c * u - s * v, origin[1] + s * u + c * v


def feature_height(f: Feature, x: np.ndarray, y: np.ndarray) -> np.ndarray:
  """Walkable top surface of one feature at (x, y), -inf outside its footprint (and everywhere for a
  structure); same shape as x."""
  out = np.full(np.shape(x), -np.inf)
  if is_structure(f):
    return out
  if isinstance(f, Stairs):
    u, v = _to_local(x, y, f.origin, f.yaw)
    inside = (np.abs(v) <= f.width / 2) & (u >= -f.landing) & (u < f.length)
    edges = np.cumsum(f.treads)
    k = np.searchsorted(edges, u, side="right")  # tread index of u (u < 0 -> 0 before landing)
    heights = f.step_heights()
    h = np.where(u < 0, f.start_height, heights[np.clip(k, 0, len(heights) - 1)])
    out = np.where(inside, h, out)
  elif isinstance(f, Slope):
    u, v = _to_local(x, y, f.origin, f.yaw)
    inside = (np.abs(v) <= f.width / 2) & (u >= 0) & (u <= f.length)
    out = np.where(inside, f.start_height + u * math.tan(f.angle), out)
  elif isinstance(f, Box):
    u, v = _to_local(x, y, f.center, f.yaw)
    inside = (np.abs(u) <= f.size[0] / 2) & (np.abs(v) <= f.size[1] / 2)
    out = np.where(inside, f.height, out)
  return out


def height_at(spec: TerrainSpec, x: np.ndarray, y: np.ndarray) -> np.ndarray:
  """Terrain height h(x, y): the highest walkable feature surface, or the ground plane (0); structures
  are left out."""
  x = np.asarray(x, dtype=np.float64)
  y = np.asarray(y, dtype=np.float64)
  h = np.zeros(np.broadcast(x, y).shape)
  for f in spec.walkable():  # a handful of features; every point is handled at once
    h = np.maximum(h, feature_height(f, x, y))
  return h
