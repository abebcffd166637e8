"""Terrain curriculum: promotion on success, demotion on failure (Sec. III-A-4)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch

from mjlab.entity import Entity
from mjlab.managers.scene_entity_config import SceneEntityCfg

if TYPE_CHECKING:
  from mjlab.envs import ManagerBasedRlEnv


def level_moves(distance: torch.Tensor, cmd_speed: torch.Tensor, fell: torch.Tensor, half_size: float,
                episode_s: float, demote_ratio: float) -> tuple[torch.Tensor, torch.Tensor]:
  """Promotion/demotion masks; all [N] -> ([N], [N]).

  Success (promote): the robot walked out of its sub-terrain (> half its size) without falling.
  Failure (demote): it fell, or covered less than ``demote_ratio`` of the commanded distance.
  Otherwise (a slow command that could not reach the edge, walked as commanded) it stays.
  """
  up = (distance > half_size) & ~fell
  down = (fell | (distance < cmd_speed * episode_s * demote_ratio)) & ~up
  return up, down


def terrain_levels(
  env: ManagerBasedRlEnv,
  env_ids: torch.Tensor,
  command_name: str,
  demote_ratio: float = 0.5,
  demote_on_fall: bool = True,
  asset_cfg: SceneEntityCfg = SceneEntityCfg("robot"),
) -> dict[str, torch.Tensor]:
  """Move resetting envs one level up on success, down on failure; logs mean level (total and per family)."""
  asset: Entity = env.scene[asset_cfg.name]
  terrain = env.scene.terrain
  gen = terrain.cfg.terrain_generator
  cmd = env.command_manager.get_command(command_name)
  distance = torch.linalg.norm(asset.data.root_link_pos_w[env_ids, :2] - env.scene.env_origins[env_ids, :2], dim=1)
  fell = env.termination_manager.terminated[env_ids] if demote_on_fall else torch.zeros_like(distance, dtype=torch.bool)
  up, down = level_moves(distance, torch.linalg.norm(cmd[env_ids, :2], dim=1), fell, gen.size[0] / 2,
                         env.max_episode_length_s, demote_ratio)
  if env.common_step_counter == 0:  # initial reset: robots are still at their spawn poses
    up, down = torch.zeros_like(up), torch.zeros_like(down)
  terrain.update_env_origins(env_ids, up, down)
  levels = terrain.terrain_levels.float()
  out = {"mean": levels.mean(), "max": levels.max()}
  for i, name in enumerate(gen.sub_terrains.keys()):
    mask = terrain.terrain_types == i
    if mask.any():
      out[name] = levels[mask].mean()
  return out
