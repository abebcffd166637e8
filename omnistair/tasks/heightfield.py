"""A dense terrain height raster built once from the compiled MuJoCo terrain, sampled in torch.

Every terrain query of the stair task (policy maps, the dense unsafe stepping penalty, hazard
detection) reads this raster instead of casting rays: a gather costs far less than a ray cast
and gives the exact surface of the box/heightfield geoms the physics collides with.

Conventions: world frame, x/y in metres; ``data[i, j]`` is the surface height at the centre of
cell ``(x0 + (i + 0.5) * res, y0 + (j + 0.5) * res)``. Outside the raster the height is
``fill_value`` (the flat border of mjlab's terrain generator sits at z = 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import torch


@dataclass
class HeightField:
  """World-frame terrain height raster on a device."""

  data: torch.Tensor  # [NX, NY]
  x0: float
  y0: float
  resolution: float
  fill_value: float = 0.0

  @property
  def shape(self) -> tuple[int, int]:
    return (int(self.data.shape[0]), int(self.data.shape[1]))

  def to(self, device: str | torch.device) -> "HeightField":
    return HeightField(self.data.to(device), self.x0, self.y0, self.resolution, self.fill_value)

  def _padded(self) -> torch.Tensor:
    """The raster with a one-cell frame of ``fill_value``, flattened (clamped indices land on it)."""
    pad = self.__dict__.get("_pad")
    if pad is None or pad.device != self.data.device:
      pad = torch.nn.functional.pad(self.data, (1, 1, 1, 1), value=self.fill_value).reshape(-1).contiguous()
      self.__dict__["_pad"] = pad
    return pad

  def sample(self, xy: torch.Tensor) -> torch.Tensor:
    """Surface height at world points (nearest cell, ``fill_value`` outside); [..., 2] -> [...].

    Cell indices are floor((p - origin) / res), clamped onto the fill frame of the padded raster.
    Clamping before the floor gives the same integers (the bounds are integers) and keeps
    infinities finite; the floor is a floor-mode division and the lookup an ``index_select`` on
    the flat raster: same values as ``torch.floor``/``torch.take``, but on CPU those two split
    tensors of a few thousand elements across threads, and each such parallel region waits
    milliseconds for a busy core on a loaded machine.
    """
    nx, ny = self.shape
    u = ((xy[..., 0] - self.x0) / self.resolution).clamp_(-1, nx)
    v = ((xy[..., 1] - self.y0) / self.resolution).clamp_(-1, ny)
    i = torch.div(u, 1.0, rounding_mode="floor").long()
    j = torch.div(v, 1.0, rounding_mode="floor").long()
    flat = i.mul_(ny + 2).add_(j).add_(ny + 3)  # (i + 1) * (ny + 2) + (j + 1)
    return self._padded().index_select(0, flat.reshape(-1)).view(flat.shape)

  def slope(self, xy: torch.Tensor, step: float | None = None) -> torch.Tensor:
    """Terrain slope magnitude |grad h| by central differences; [..., 2] -> [...].

    The four neighbours (+x, -x, +y, -y) are read in one lookup.
    """
    h = self.resolution if step is None else step
    off = torch.tensor([[h, 0.0], [-h, 0.0], [0.0, h], [0.0, -h]], device=xy.device, dtype=xy.dtype)
    return self.slope_from_neighbours(self.sample(xy.unsqueeze(-2) + off), h)

  @staticmethod
  def slope_from_neighbours(s: torch.Tensor, step: float) -> torch.Tensor:
    """|grad h| from heights at (+x, -x, +y, -y) neighbours ``step`` away; [..., 4] -> [...]."""
    gx = (s[..., 0] - s[..., 1]) / (2 * step)
    gy = (s[..., 2] - s[..., 3]) / (2 * step)
    return torch.sqrt(gx * gx + gy * gy)


def from_function(fn, x_range: tuple[float, float], y_range: tuple[float, float], resolution: float,
                  device: str = "cpu", fill_value: float = 0.0) -> HeightField:
  """Raster of an analytic height function ``fn(x, y) -> z`` (numpy, broadcasting); for tests."""
  nx = int(round((x_range[1] - x_range[0]) / resolution))
  ny = int(round((y_range[1] - y_range[0]) / resolution))
  xs = x_range[0] + (np.arange(nx) + 0.5) * resolution
  ys = y_range[0] + (np.arange(ny) + 0.5) * resolution
  xx, yy = np.meshgrid(xs, ys, indexing="ij")
  z = np.asarray(fn(xx, yy), dtype=np.float32) * np.ones_like(xx, dtype=np.float32)
  return HeightField(torch.from_numpy(z).to(device), x_range[0], y_range[0], resolution, fill_value)


def _terrain_geom_ids(model: mujoco.MjModel, body_name: str) -> list[int]:
  bids = [b for b in range(model.nbody) if model.body(b).name.split("/")[-1] == body_name]
  if not bids:
    raise ValueError(f"no body named {body_name!r} in the model")
  return [g for g in range(model.ngeom) if int(model.geom_bodyid[g]) in bids]


def rasterize_model(
  model: mujoco.MjModel,
  x_range: tuple[float, float],
  y_range: tuple[float, float],
  resolution: float = 0.025,
  body_name: str = "terrain",
  fill_value: float = 0.0,
  device: str = "cpu",
) -> HeightField:
  """Height raster of the static terrain body of a compiled model.

  Supports boxes rotated about z only (mjlab's primitive terrains), heightfields and planes.
  The terrain body must sit at the world origin (mjlab's generator puts it there).
  """
  nx = int(np.ceil((x_range[1] - x_range[0]) / resolution))
  ny = int(np.ceil((y_range[1] - y_range[0]) / resolution))
  xs = x_range[0] + (np.arange(nx) + 0.5) * resolution
  ys = y_range[0] + (np.arange(ny) + 0.5) * resolution
  height = np.full((nx, ny), -np.inf, dtype=np.float32)
  touched = np.zeros((nx, ny), dtype=bool)

  def idx_range(lo: float, hi: float, origin: float, n: int) -> tuple[int, int]:
    a = int(np.clip(np.ceil((lo - origin) / resolution - 0.5), 0, n))
    b = int(np.clip(np.floor((hi - origin) / resolution - 0.5) + 1, 0, n))
    return a, b

  for g in _terrain_geom_ids(model, body_name):
    gtype = int(model.geom_type[g])
    pos = model.geom_pos[g].astype(np.float64)
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, model.geom_quat[g])
    rot = mat.reshape(3, 3)
    if gtype == mujoco.mjtGeom.mjGEOM_BOX:
      if abs(rot[2, 2] - 1.0) > 1e-6:
        raise ValueError(f"geom {g}: only boxes rotated about z are supported")
      sx, sy, sz = model.geom_size[g]
      corners = np.array([[sx, sy], [sx, -sy], [-sx, sy], [-sx, -sy]]) @ rot[:2, :2].T + pos[:2]
      i0, i1 = idx_range(corners[:, 0].min(), corners[:, 0].max(), x_range[0], nx)
      j0, j1 = idx_range(corners[:, 1].min(), corners[:, 1].max(), y_range[0], ny)
      if i0 >= i1 or j0 >= j1:
        continue
      cx, cy = np.meshgrid(xs[i0:i1] - pos[0], ys[j0:j1] - pos[1], indexing="ij")
      lx = rot[0, 0] * cx + rot[1, 0] * cy
      ly = rot[0, 1] * cx + rot[1, 1] * cy
      inside = (np.abs(lx) <= sx + 1e-9) & (np.abs(ly) <= sy + 1e-9)
      top = np.float32(pos[2] + sz)
      blk = height[i0:i1, j0:j1]
      blk[inside] = np.maximum(blk[inside], top)
      touched[i0:i1, j0:j1] |= inside
    elif gtype == mujoco.mjtGeom.mjGEOM_HFIELD:
      hid = int(model.geom_dataid[g])
      rx, ry, ztop, _ = model.hfield_size[hid]
      nrow, ncol = int(model.hfield_nrow[hid]), int(model.hfield_ncol[hid])
      adr = int(model.hfield_adr[hid])
      data = model.hfield_data[adr: adr + nrow * ncol].reshape(nrow, ncol)
      i0, i1 = idx_range(pos[0] - rx, pos[0] + rx, x_range[0], nx)
      j0, j1 = idx_range(pos[1] - ry, pos[1] + ry, y_range[0], ny)
      if i0 >= i1 or j0 >= j1:
        continue
      cx, cy = np.meshgrid(xs[i0:i1] - pos[0], ys[j0:j1] - pos[1], indexing="ij")
      lx = rot[0, 0] * cx + rot[1, 0] * cy
      ly = rot[0, 1] * cx + rot[1, 1] * cy
      # MuJoCo: columns run along x, rows along y; vertices span [-r, r]. Bilinear inside a cell.
      u = np.clip((lx + rx) / (2 * rx) * (ncol - 1), 0, ncol - 1)
      v = np.clip((ly + ry) / (2 * ry) * (nrow - 1), 0, nrow - 1)
      c0 = np.clip(np.floor(u).astype(int), 0, max(ncol - 2, 0))
      r0 = np.clip(np.floor(v).astype(int), 0, max(nrow - 2, 0))
      c1, r1 = np.minimum(c0 + 1, ncol - 1), np.minimum(r0 + 1, nrow - 1)
      fu, fv = u - c0, v - r0
      z = ((1 - fu) * (1 - fv) * data[r0, c0] + fu * (1 - fv) * data[r0, c1]
           + (1 - fu) * fv * data[r1, c0] + fu * fv * data[r1, c1])
      z = (pos[2] + z * ztop).astype(np.float32)
      inside = (np.abs(lx) <= rx) & (np.abs(ly) <= ry)
      blk = height[i0:i1, j0:j1]
      blk[inside] = np.maximum(blk[inside], z[inside])
      touched[i0:i1, j0:j1] |= inside
    elif gtype == mujoco.mjtGeom.mjGEOM_PLANE:
      sx, sy = model.geom_size[g][:2]
      if sx <= 0 or sy <= 0:  # infinite plane
        height = np.maximum(height, np.float32(pos[2]))
        touched[:] = True
        continue
      i0, i1 = idx_range(pos[0] - sx, pos[0] + sx, x_range[0], nx)
      j0, j1 = idx_range(pos[1] - sy, pos[1] + sy, y_range[0], ny)
      height[i0:i1, j0:j1] = np.maximum(height[i0:i1, j0:j1], np.float32(pos[2]))
      touched[i0:i1, j0:j1] = True
    # Other geom types (lights, visual meshes) carry no walkable surface.
  height[~touched] = fill_value
  return HeightField(torch.from_numpy(height).to(device), float(x_range[0]), float(y_range[0]),
                     float(resolution), float(fill_value))
