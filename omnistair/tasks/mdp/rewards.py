"""Reward terms of Table I and the dense unsafe stepping penalty (Eqs. (4)-(10)).

Functions return the raw expression (penalties as non-negative magnitudes, mjlab style); the
weight carries the sign, so ``weight * term`` is what enters the return.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch

from mjlab.entity import Entity
from mjlab.managers.manager_base import ManagerTermBase
from mjlab.managers.reward_manager import RewardTermCfg
from mjlab.managers.scene_entity_config import SceneEntityCfg
from mjlab.sensor import ContactSensor
from omnistair.tasks.mdp.observations import FEET_SITES, base_yaw, get_height_field, sites_pos_w, support_z
from omnistair.tasks.safety import UnsafeSteppingCfg, UnsafeSteppingPenalty

if TYPE_CHECKING:
  from mjlab.envs import ManagerBasedRlEnv

_ROBOT = SceneEntityCfg("robot")
_FEET = SceneEntityCfg("robot", site_names=FEET_SITES)


def linear_vel_tracking(env: ManagerBasedRlEnv, command_name: str, sharpness: float = 4.0,
                        asset_cfg: SceneEntityCfg = _ROBOT) -> torch.Tensor:
  """exp(-4 ||v_xy - v_xy^cmd||^2) in the base frame; [B]."""
  asset: Entity = env.scene[asset_cfg.name]
  cmd = env.command_manager.get_command(command_name)
  err = torch.sum(torch.square(cmd[:, :2] - asset.data.root_link_lin_vel_b[:, :2]), dim=1)
  return torch.exp(-sharpness * err)


def angular_vel_tracking(env: ManagerBasedRlEnv, command_name: str, sharpness: float = 4.0,
                         asset_cfg: SceneEntityCfg = _ROBOT) -> torch.Tensor:
  """exp(-4 (w_z - w_z^cmd)^2); [B]."""
  asset: Entity = env.scene[asset_cfg.name]
  cmd = env.command_manager.get_command(command_name)
  return torch.exp(-sharpness * torch.square(cmd[:, 2] - asset.data.root_link_ang_vel_b[:, 2]))


def base_height(env: ManagerBasedRlEnv, target_height: float, sharpness: float = 400.0,
                asset_cfg: SceneEntityCfg = _FEET) -> torch.Tensor:
  """exp(-400 (h - h_tar)^2), h = pelvis height above the lowest sole (foot frame F); [B]."""
  asset: Entity = env.scene[asset_cfg.name]
  h = asset.data.root_link_pos_w[:, 2] - support_z(env, asset_cfg)
  return torch.exp(-sharpness * torch.square(h - target_height))


def feet_air_time(env: ManagerBasedRlEnv, sensor_name: str, command_name: str, threshold: float = 1.0,
                  command_threshold: float = 0.1) -> torch.Tensor:
  """1(single stance) * min(t_air of the swing foot, t_c of the stance foot, 1.0), zero for standing commands; [B]."""
  sensor: ContactSensor = env.scene[sensor_name]
  air, contact = sensor.data.current_air_time, sensor.data.current_contact_time  # [B, F]
  in_contact = contact > 0.0
  in_mode = torch.where(in_contact, contact, air)  # [B, F]
  single = torch.sum(in_contact.int(), dim=1) == 1
  # amin, not min(dim).values: same value, but ATen's min-with-indices splits even [B, 2] across threads.
  r = torch.clamp(torch.amin(torch.where(single.unsqueeze(-1), in_mode, 0.0), dim=1), max=threshold)
  cmd = env.command_manager.get_command(command_name)
  return r * (torch.linalg.norm(cmd[:, :2], dim=1) > command_threshold).float()


def base_lin_vel_z(env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg = _ROBOT) -> torch.Tensor:
  """||v_z||^2 in the base frame; [B]."""
  asset: Entity = env.scene[asset_cfg.name]
  return torch.square(asset.data.root_link_lin_vel_b[:, 2])


def base_ang_vel_xy(env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg = _ROBOT) -> torch.Tensor:
  """||w_xy||^2 in the base frame; [B]."""
  asset: Entity = env.scene[asset_cfg.name]
  return torch.sum(torch.square(asset.data.root_link_ang_vel_b[:, :2]), dim=1)


def base_orientation(env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg = _ROBOT) -> torch.Tensor:
  """||g_xy||^2 of the projected gravity (||g|| itself is always 1); [B]."""
  asset: Entity = env.scene[asset_cfg.name]
  return torch.sum(torch.square(asset.data.projected_gravity_b[:, :2]), dim=1)


def joint_action_rate(env: ManagerBasedRlEnv) -> torch.Tensor:
  """||a_t - a_{t-1}||^2; [B]."""
  am = env.action_manager
  return torch.sum(torch.square(am.action - am.prev_action), dim=1)


def joint_action_smooth(env: ManagerBasedRlEnv) -> torch.Tensor:
  """||a_t - 2 a_{t-1} + a_{t-2}||^2; [B]."""
  am = env.action_manager
  return torch.sum(torch.square(am.action - 2 * am.prev_action + am.prev_prev_action), dim=1)


def joint_acceleration(env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg = _ROBOT) -> torch.Tensor:
  """||qdd||^2; [B]."""
  asset: Entity = env.scene[asset_cfg.name]
  return torch.sum(torch.square(asset.data.joint_acc[:, asset_cfg.joint_ids]), dim=1)


def joint_torques(env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg = _ROBOT) -> torch.Tensor:
  """||tau||^2 of the actuator (PD) forces; [B]."""
  asset: Entity = env.scene[asset_cfg.name]
  return torch.sum(torch.square(asset.data.actuator_force[:, asset_cfg.actuator_ids]), dim=1)


def feet_slide(env: ManagerBasedRlEnv, sensor_name: str, asset_cfg: SceneEntityCfg = _FEET) -> torch.Tensor:
  """sum over feet of 1(c_i) ||v_i,xy||^2; [B]."""
  asset: Entity = env.scene[asset_cfg.name]
  sensor: ContactSensor = env.scene[sensor_name]
  in_contact = (sensor.data.found > 0).float()  # [B, F]
  vel = asset.data.site_lin_vel_w[:, asset_cfg.site_ids, :2]  # [B, F, 2]
  return torch.sum(in_contact * torch.sum(torch.square(vel), dim=-1), dim=1)


def joint_deviation(env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg = _ROBOT) -> torch.Tensor:
  """sum_j (q_j - q_nom,j)^2 around the default pose; [B]."""
  asset: Entity = env.scene[asset_cfg.name]
  q = asset.data.joint_pos[:, asset_cfg.joint_ids]
  q0 = asset.data.default_joint_pos[:, asset_cfg.joint_ids]
  return torch.sum(torch.square(q - q0), dim=1)


def termination(env: ManagerBasedRlEnv) -> torch.Tensor:
  """1(terminate), time-outs excluded; [B]."""
  return env.termination_manager.terminated.float()


class unsafe_stepping(ManagerTermBase):
  """r_safe = w1 r_colli + w2 r_edge summed over feet (Eq. (10), <= 0); [B].

  Class-based so that the penalty's constant tensors (cone, samples, patch) are built once; the
  value is ``safety.unsafe_stepping_penalty``'s (tested equal).
  """

  def __init__(self, cfg: RewardTermCfg, env: ManagerBasedRlEnv):
    super().__init__(env)
    self.penalty = UnsafeSteppingPenalty(cfg.params.get("cfg") or UnsafeSteppingCfg(), env.device)

  def __call__(self, env: ManagerBasedRlEnv, command_name: str, cfg: UnsafeSteppingCfg | None = None,
               asset_cfg: SceneEntityCfg = _FEET) -> torch.Tensor:
    # ``cfg`` (the same params object every call) was read once in __init__.
    asset: Entity = env.scene[asset_cfg.name]
    hf = get_height_field(env)
    feet = sites_pos_w(asset, asset_cfg.site_ids)  # [B, F, 3]
    vel = asset.data.site_lin_vel_w[:, asset_cfg.site_ids, :2]  # [B, F, 2]
    yaw = base_yaw(asset.data.root_link_quat_w)  # [B]
    cmd = env.command_manager.get_command(command_name)[:, :2]  # [B, 2] base frame
    r_safe, r_colli, r_edge = self.penalty(hf, feet[..., :2], feet[..., 2], vel, yaw, cmd)
    log = env.extras.setdefault("log", {})
    log["Metrics/unsafe_colli_mean"] = r_colli.sum(-1).mean()
    log["Metrics/unsafe_edge_mean"] = r_edge.sum(-1).mean()
    return r_safe
