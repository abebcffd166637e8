"""Observation terms: the robot-centric elevation map on the project grid, in the foot frame F."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch

from mjlab.entity import Entity
from mjlab.managers.scene_entity_config import SceneEntityCfg
from mjlab.utils.noise.noise_cfg import NoiseCfg
from omnistair.grid import GRID
from omnistair.tasks.heightfield import HeightField, rasterize_model

if TYPE_CHECKING:
  from mjlab.envs import ManagerBasedRlEnv

FEET_SITES = ("left_foot", "right_foot")
"""G1 sole-centre sites (g1.xml: 0.037 m below ankle_roll_link, at the capsule soles)."""
_FEET_CFG = SceneEntityCfg("robot", site_names=FEET_SITES)

HEIGHT_FIELD_RESOLUTION = 0.02
"""Cell size (m) of the world terrain raster all terrain queries read."""


def get_height_field(env: ManagerBasedRlEnv, resolution: float = HEIGHT_FIELD_RESOLUTION) -> HeightField:
  """The env's terrain raster, built once from the compiled model on first use."""
  hf = getattr(env, "_omnistair_height_field", None)
  if hf is not None:
    return hf
  terrain = env.scene.terrain
  gen = terrain.cfg.terrain_generator if terrain is not None else None
  margin = 2.0
  if gen is not None:
    ncols = len(gen.sub_terrains) if gen.curriculum else gen.num_cols
    hx = gen.num_rows * gen.size[0] / 2 + margin
    hy = ncols * gen.size[1] / 2 + margin
  else:  # plane: only the area the robots can reach matters
    hx = hy = 10.0
  hf = rasterize_model(env.sim.mj_model, (-hx, hx), (-hy, hy), resolution, device=str(env.device))
  env._omnistair_height_field = hf
  return hf


def base_yaw(quat_w: torch.Tensor) -> torch.Tensor:
  """Heading of (w, x, y, z) quaternions; [B, 4] -> [B]."""
  w, x, y, z = quat_w.unbind(-1)
  return torch.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def sites_pos_w(asset: Entity, site_ids: list[int] | slice) -> torch.Tensor:
  """World positions of an entity's sites, ``asset.data.site_pos_w[:, site_ids]``; [B, S, 3].

  Read straight from the sim's ``site_xpos``: mjlab's ``site_pos_w`` slices ``site_pose_w``, which
  also converts the rotation matrix of every site of the entity to a quaternion on each access.
  """
  d = asset.data
  return d.data.site_xpos[:, d.indexing.site_ids[site_ids]]


def support_z(env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg = _FEET_CFG) -> torch.Tensor:
  """Foot frame origin height: z of the lowest sole; [B]."""
  asset: Entity = env.scene[asset_cfg.name]
  return sites_pos_w(asset, asset_cfg.site_ids)[..., 2].amin(dim=-1)


def grid_points_w(base_xy: torch.Tensor, yaw: torch.Tensor, centers: torch.Tensor) -> torch.Tensor:
  """World XY of the grid cell centres; base_xy [B, 2], yaw [B], centers [NX, NY, 2] -> [B, NX, NY, 2]."""
  c, s = torch.cos(yaw).view(-1, 1, 1), torch.sin(yaw).view(-1, 1, 1)
  lx, ly = centers[..., 0], centers[..., 1]
  wx = base_xy[:, 0].view(-1, 1, 1) + c * lx - s * ly
  wy = base_xy[:, 1].view(-1, 1, 1) + s * lx + c * ly
  return torch.stack([wx, wy], dim=-1)


def local_height_map(hf: HeightField, base_xy: torch.Tensor, yaw: torch.Tensor, ref_z: torch.Tensor,
                     centers: torch.Tensor) -> torch.Tensor:
  """Terrain height minus ref_z at the grid cells around each robot; -> [B, NX, NY]."""
  return hf.sample(grid_points_w(base_xy, yaw, centers)) - ref_z.view(-1, 1, 1)


_CENTERS_CACHE: dict[str, torch.Tensor] = {}


def grid_centers(device: str | torch.device) -> torch.Tensor:
  """omnistair.grid.GRID cell centres as a tensor; [28, 20, 2]."""
  key = str(device)
  if key not in _CENTERS_CACHE:
    _CENTERS_CACHE[key] = torch.as_tensor(GRID.centers_xy(), dtype=torch.float32, device=device)
  return _CENTERS_CACHE[key]


def height_map(
  env: ManagerBasedRlEnv,
  clip: tuple[float, float] = (-1.0, 1.0),
  asset_cfg: SceneEntityCfg = _FEET_CFG,
) -> torch.Tensor:
  """Robot-centric elevation map on GRID in the foot frame F (heights above the lowest sole); [B, 28, 20].

  The actor and critic groups read the same clean map in one observation pass; it is computed
  once and reused while the sim state is unchanged (same step counters and root positions).
  """
  asset: Entity = env.scene[asset_cfg.name]
  pos = asset.data.root_link_pos_w
  key = (env.common_step_counter, getattr(env, "_sim_step_counter", 0), clip)
  cache = getattr(env, "_omnistair_map_cache", None)
  if cache is not None and cache[0] == key and torch.equal(cache[1], pos):
    return cache[2].clone()
  hf = get_height_field(env)
  yaw = base_yaw(asset.data.root_link_quat_w)
  m = local_height_map(hf, pos[:, :2], yaw, support_z(env, asset_cfg), grid_centers(env.device))
  m = m.clamp(clip[0], clip[1])
  env._omnistair_map_cache = (key, pos.clone(), m)
  return m.clone()


@dataclass(kw_only=True)
class MapNoiseCfg(NoiseCfg):
  """Elevation-map augmentation: per-cell uniform noise, a per-map vertical offset, cell dropout.

  Dropped cells read 0, the value invalid cells hold in omnistair.perception.LocalMap.
  """

  cell_noise: float = 0.02
  """Half-width (m) of the uniform noise added to every cell."""
  offset_noise: float = 0.03
  """Half-width (m) of one uniform vertical offset per map (odometry / support z error)."""
  dropout_prob: float = 0.05
  """Probability that a cell is dropped (set to 0)."""

  def apply(self, data: torch.Tensor) -> torch.Tensor:
    out = data + (torch.rand_like(data) * 2 - 1) * self.cell_noise
    off = (torch.rand(data.shape[0], *([1] * (data.dim() - 1)), device=data.device) * 2 - 1) * self.offset_noise
    out = out + off
    keep = torch.rand_like(data) >= self.dropout_prob
    return torch.where(keep, out, torch.zeros_like(out))
