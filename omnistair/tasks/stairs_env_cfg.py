"""The G1 stair task (paper Sec. III-A) on mjlab: env configs built by factory functions.

Three variants share everything but the policy input layout and the penalty:

* ``unitree_g1_stairs_env_cfg``: the full method (CNN maps, unsafe stepping penalty);
* ``unitree_g1_stairs_nopenalty_env_cfg``: the same without the penalty;
* ``unitree_g1_stairs_naive_env_cfg``: flattened maps for a plain MLP, no penalty ("Naive").
"""

from __future__ import annotations

import math

from mjlab.envs import ManagerBasedRlEnvCfg
from mjlab.envs import mdp as envs_mdp
from mjlab.managers.curriculum_manager import CurriculumTermCfg
from mjlab.managers.event_manager import EventTermCfg
from mjlab.managers.observation_manager import ObservationGroupCfg, ObservationTermCfg
from mjlab.managers.reward_manager import RewardTermCfg
from mjlab.managers.scene_entity_config import SceneEntityCfg
from mjlab.tasks.velocity import mdp as vel_mdp
from mjlab.tasks.velocity.config.g1.env_cfgs import unitree_g1_rough_env_cfg
from mjlab.tasks.velocity.mdp import UniformVelocityCommandCfg
from mjlab.utils.noise import UniformNoiseCfg as Unoise
from omnistair.tasks import mdp
from omnistair.tasks.safety import UnsafeSteppingCfg

MAP_HISTORY = 5
"""h of the paper: elevation-map frames stacked for the policy and the critic."""

G1_TARGET_BASE_HEIGHT = 0.76
"""h_tar (m): pelvis above the soles in mjlab's G1 knees-bent default pose."""

ACTOR_PROPRIO = ("base_ang_vel", "projected_gravity", "command", "joint_pos", "joint_vel", "actions")
"""o_t of Eq. (2), in the paper's order."""

TABLE1_JOINT_TORQUE_WEIGHT = -0.2
"""Table I's weight on ||tau||^2 as printed. At the standing pose (mjlab's G1 default pose held by the
PD actuators) gravity alone makes ||tau||^2 about 700-1000 N^2 m^2, so this term costs 140-200 per
step, against at most 5 + 5 from both tracking terms: every step alive costs more than the one-off
-250 of a fall, so falling early is the best return (docs/loco.md). To train with it as
printed: ``make_stairs_env_cfg(joint_torques_weight=TABLE1_JOINT_TORQUE_WEIGHT)``,
``omnistair loco train --joint-torques-weight -0.2`` or mjlab's
``train <task> --env.rewards.joint-torques.weight -0.2``."""

JOINT_TORQUE_WEIGHT = -2e-5
"""The registered tasks' weight on ||tau||^2 (not Table I's printed -0.2: see
:data:`TABLE1_JOINT_TORQUE_WEIGHT`). At the standing pose it costs 0.014-0.020 per step, under 1 % of
the tracking terms' 8.5-9.2, so the torque term shapes the gait instead of deciding whether to live;
it is 1e-4 of the printed value, the order of legged_gym's -1e-5 on the same ||tau||^2, and the value
``scripts/gpu_train.sh`` trains with. The standing-pose numbers: ``python -m omnistair.tasks.standing``
(tested in tests/tasks/test_torque_default.py)."""

REWARD_WEIGHTS: dict[str, float] = {
  "linear_vel_tracking": 5.0,
  "angular_vel_tracking": 5.0,
  "base_height": 1.0,
  "feet_air_time": 7.0,
  "base_lin_vel_z": -1.0,
  "base_ang_vel_xy": -0.05,
  "base_orientation": -6.0,
  "joint_action_rate": -0.01,
  "joint_action_smooth": -0.01,
  "joint_acceleration": -1e-6,
  "joint_torques": JOINT_TORQUE_WEIGHT,
  "feet_slide": -0.1,
  "joint_deviation": -0.5,
  "termination": -250.0,
  "unsafe_stepping": 1.0,
}
"""The registered tasks' weights, keyed by Table I's names (snake case): Table I as printed except
``joint_torques`` (:data:`JOINT_TORQUE_WEIGHT`, see :data:`TABLE1_JOINT_TORQUE_WEIGHT`)."""


def _map_term(noisy: bool) -> ObservationTermCfg:
  return ObservationTermCfg(
    func=mdp.height_map,
    params={"clip": (-1.0, 1.0)},
    noise=mdp.MapNoiseCfg() if noisy else None,
    history_length=MAP_HISTORY,
    flatten_history_dim=False,
  )


def _observations(flatten_maps: bool) -> dict[str, ObservationGroupCfg]:
  actor = {
    "base_ang_vel": ObservationTermCfg(func=vel_mdp.builtin_sensor, params={"sensor_name": "robot/imu_ang_vel"},
                                       noise=Unoise(n_min=-0.2, n_max=0.2)),
    "projected_gravity": ObservationTermCfg(func=vel_mdp.projected_gravity, noise=Unoise(n_min=-0.05, n_max=0.05)),
    "command": ObservationTermCfg(func=vel_mdp.generated_commands, params={"command_name": "twist"}),
    "joint_pos": ObservationTermCfg(func=vel_mdp.joint_pos_rel, params={"biased": True},
                                    noise=Unoise(n_min=-0.01, n_max=0.01)),
    "joint_vel": ObservationTermCfg(func=vel_mdp.joint_vel_rel, noise=Unoise(n_min=-1.5, n_max=1.5)),
    "actions": ObservationTermCfg(func=vel_mdp.last_action),
  }
  critic = {
    "base_lin_vel": ObservationTermCfg(func=vel_mdp.builtin_sensor, params={"sensor_name": "robot/imu_lin_vel"}),
    **{k: ObservationTermCfg(func=v.func, params=dict(v.params)) for k, v in actor.items()},
  }
  critic["joint_pos"] = ObservationTermCfg(func=vel_mdp.joint_pos_rel)
  actor_map, critic_map = _map_term(noisy=True), _map_term(noisy=False)
  if flatten_maps:
    actor_map.flatten_history_dim = critic_map.flatten_history_dim = True
  return {
    "actor": ObservationGroupCfg(terms=actor, concatenate_terms=True, enable_corruption=True),
    "actor_map": ObservationGroupCfg(terms={"height_map": actor_map}, concatenate_terms=True,
                                     enable_corruption=True),
    "critic": ObservationGroupCfg(terms=critic, concatenate_terms=True, enable_corruption=False),
    "critic_map": ObservationGroupCfg(terms={"height_map": critic_map}, concatenate_terms=True,
                                      enable_corruption=False),
  }


def _rewards(penalty: bool, unsafe_cfg: UnsafeSteppingCfg, joint_torques_weight: float) -> dict[str, RewardTermCfg]:
  w = {**REWARD_WEIGHTS, "joint_torques": joint_torques_weight}
  feet = SceneEntityCfg("robot", site_names=mdp.FEET_SITES)
  r = {
    "linear_vel_tracking": RewardTermCfg(func=mdp.linear_vel_tracking, weight=w["linear_vel_tracking"],
                                         params={"command_name": "twist", "sharpness": 4.0}),
    "angular_vel_tracking": RewardTermCfg(func=mdp.angular_vel_tracking, weight=w["angular_vel_tracking"],
                                          params={"command_name": "twist", "sharpness": 4.0}),
    "base_height": RewardTermCfg(func=mdp.base_height, weight=w["base_height"],
                                 params={"target_height": G1_TARGET_BASE_HEIGHT, "sharpness": 400.0,
                                         "asset_cfg": feet}),
    "feet_air_time": RewardTermCfg(func=mdp.feet_air_time, weight=w["feet_air_time"],
                                   params={"sensor_name": "feet_ground_contact", "command_name": "twist",
                                           "threshold": 1.0, "command_threshold": 0.1}),
    "base_lin_vel_z": RewardTermCfg(func=mdp.base_lin_vel_z, weight=w["base_lin_vel_z"]),
    "base_ang_vel_xy": RewardTermCfg(func=mdp.base_ang_vel_xy, weight=w["base_ang_vel_xy"]),
    "base_orientation": RewardTermCfg(func=mdp.base_orientation, weight=w["base_orientation"]),
    "joint_action_rate": RewardTermCfg(func=mdp.joint_action_rate, weight=w["joint_action_rate"]),
    "joint_action_smooth": RewardTermCfg(func=mdp.joint_action_smooth, weight=w["joint_action_smooth"]),
    "joint_acceleration": RewardTermCfg(func=mdp.joint_acceleration, weight=w["joint_acceleration"],
                                        params={"asset_cfg": SceneEntityCfg("robot", joint_names=(".*",))}),
    "joint_torques": RewardTermCfg(func=mdp.joint_torques, weight=w["joint_torques"],
                                   params={"asset_cfg": SceneEntityCfg("robot", actuator_names=(".*",))}),
    "feet_slide": RewardTermCfg(func=mdp.feet_slide, weight=w["feet_slide"],
                                params={"sensor_name": "feet_ground_contact", "asset_cfg": feet}),
    "joint_deviation": RewardTermCfg(func=mdp.joint_deviation, weight=w["joint_deviation"],
                                     params={"asset_cfg": SceneEntityCfg("robot", joint_names=(".*",))}),
    "termination": RewardTermCfg(func=mdp.termination, weight=w["termination"]),
  }
  if penalty:
    r["unsafe_stepping"] = RewardTermCfg(func=mdp.unsafe_stepping, weight=w["unsafe_stepping"],
                                         params={"command_name": "twist", "cfg": unsafe_cfg, "asset_cfg": feet})
  return r


def make_stairs_env_cfg(play: bool = False, penalty: bool = True, flatten_maps: bool = False,
                        unsafe_cfg: UnsafeSteppingCfg | None = None,
                        joint_torques_weight: float = JOINT_TORQUE_WEIGHT) -> ManagerBasedRlEnvCfg:
  """The stair task built on mjlab's G1 velocity config (robot, actuators, sensors, events).

  ``joint_torques_weight``: the weight on ||tau||^2; :data:`TABLE1_JOINT_TORQUE_WEIGHT` trains with
  Table I's printed -0.2 (with which falling early is the best return, see there).
  """
  cfg = unitree_g1_rough_env_cfg(play=False)

  # Terrain: the paper's curriculum grid; all terrain queries read a raster of it, so the
  # stock ray-cast scanners are dropped.
  cfg.scene.terrain.terrain_generator = mdp.stairs_terrain_generator_cfg()
  cfg.scene.terrain.max_init_terrain_level = 2
  cfg.scene.sensors = tuple(s for s in cfg.scene.sensors if s.name not in ("terrain_scan", "foot_height_scan"))

  # Omnidirectional commands: backward and lateral included.
  twist = cfg.commands["twist"]
  assert isinstance(twist, UniformVelocityCommandCfg)
  twist.ranges = UniformVelocityCommandCfg.Ranges(
    lin_vel_x=(-1.0, 1.0), lin_vel_y=(-0.6, 0.6), ang_vel_z=(-1.0, 1.0), heading=(-math.pi, math.pi))
  twist.rel_standing_envs = 0.05
  twist.rel_heading_envs = 0.3
  twist.rel_forward_envs = 0.0

  cfg.observations = _observations(flatten_maps)
  cfg.rewards = _rewards(penalty, unsafe_cfg or UnsafeSteppingCfg(), joint_torques_weight)
  cfg.metrics = {}
  cfg.curriculum = {
    "terrain_levels": CurriculumTermCfg(func=mdp.terrain_levels,
                                        params={"command_name": "twist", "demote_ratio": 0.5,
                                                "demote_on_fall": True}),
  }
  cfg.terminations["fell_over"].params["limit_angle"] = math.radians(60.0)

  if play:
    cfg.episode_length_s = int(1e9)
    cfg.observations["actor"].enable_corruption = False
    cfg.observations["actor_map"].enable_corruption = False
    cfg.events.pop("push_robot", None)
    cfg.terminations.pop("out_of_terrain_bounds", None)
    cfg.curriculum = {}
    cfg.events["randomize_terrain"] = EventTermCfg(func=envs_mdp.randomize_terrain, mode="reset", params={})
    cfg.scene.terrain.terrain_generator.curriculum = True
    cfg.scene.terrain.terrain_generator.border_width = 10.0
  return cfg


def unitree_g1_stairs_env_cfg(play: bool = False) -> ManagerBasedRlEnvCfg:
  """Ours: CNN-ready map history and the dense unsafe stepping penalty."""
  return make_stairs_env_cfg(play=play, penalty=True)


def unitree_g1_stairs_nopenalty_env_cfg(play: bool = False) -> ManagerBasedRlEnvCfg:
  """Ours w/o penalty."""
  return make_stairs_env_cfg(play=play, penalty=False)


def unitree_g1_stairs_naive_env_cfg(play: bool = False) -> ManagerBasedRlEnvCfg:
  """Naive: flattened maps for a plain MLP, no penalty."""
  return make_stairs_env_cfg(play=play, penalty=False, flatten_maps=True)
