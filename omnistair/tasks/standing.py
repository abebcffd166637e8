"""The reward of a stair task at the standing pose: what each term pays per step while the PD
actuators hold the G1 at its default pose (zero actions) on flat ground under a standing command.

This is where the joint-torque weight shows its scale (``stairs_env_cfg.TABLE1_JOINT_TORQUE_WEIGHT``):
gravity alone makes ||tau||^2 several hundred N^2 m^2 there, against at most 5 + 5 from the tracking
terms. ``python -m omnistair.tasks.standing`` prints it (JSON on stdout, the env's banners on stderr).
"""

from __future__ import annotations

import contextlib
import sys

import torch

from omnistair.strict_json import dumps

TASK = "Omnistair-Stairs-Unitree-G1"


def standing_rewards(task: str = TASK, num_envs: int = 4, settle_steps: int = 10, steps: int = 40,
                     seed: int = 0, device: str = "cpu") -> dict:
  """Per-term reward per step (weight x term, before mjlab's dt scaling), mean over ``steps`` policy
  steps after ``settle_steps`` (the robots are dropped from 1-5 cm), one value per env.

  The registered task's config with the pushes off, every robot on level 0 of the curriculum (risers
  and slopes of height 0) and every command a standing one (zero velocity). Returns ``{"terms":
  {name: [B]}, "tau_sq": [B] ||tau||^2 (N^2 m^2), "tracking": [B] both tracking terms, "total": [B],
  "weights": {name: weight}, "terminated": bool}``.
  """
  from mjlab.tasks.registry import load_env_cfg
  from omnistair.tasks.tools import make_env

  cfg = load_env_cfg(task)
  cfg.events.pop("push_robot", None)
  cfg.scene.terrain.max_init_terrain_level = 0
  twist = cfg.commands["twist"]
  twist.rel_standing_envs = 1.0
  twist.rel_heading_envs = 0.0
  env = make_env(task, num_envs, device, seed=seed, env_cfg=cfg)
  try:
    env.reset()
    act = torch.zeros(num_envs, env.action_manager.total_action_dim, device=device)
    rm = env.reward_manager
    names = list(rm.active_terms)
    acc = torch.zeros(num_envs, len(names), device=device)
    terminated = False
    for i in range(settle_steps + steps):
      env.step(act)
      terminated |= bool(env.termination_manager.terminated.any())
      if i >= settle_steps:
        acc += rm._step_reward  # [B, T] weight x term of this step, not scaled by dt
    mean = (acc / steps).cpu()  # [B, T]
    weights = {n: float(rm.get_term_cfg(n).weight) for n in names}
  finally:
    env.close()
  terms = {n: mean[:, j] for j, n in enumerate(names)}
  w_tau = weights["joint_torques"]
  return {
    "task": task, "num_envs": num_envs, "settle_steps": settle_steps, "steps": steps,
    "weights": weights,
    "terms": {n: v.tolist() for n, v in terms.items()},
    "tau_sq": (terms["joint_torques"] / w_tau).tolist() if w_tau else None,
    "tracking": (terms["linear_vel_tracking"] + terms["angular_vel_tracking"]).tolist(),
    "total": mean.sum(dim=1).tolist(),
    "terminated": terminated,
  }


def main(task: str = TASK, num_envs: int = 4, settle_steps: int = 10, steps: int = 40, seed: int = 0) -> int:
  """Print :func:`standing_rewards` as one JSON document."""
  with contextlib.redirect_stdout(sys.stderr):  # mjlab's manager tables, Warp's module loads
    res = standing_rewards(task, num_envs, settle_steps, steps, seed)
  print(dumps(res))
  return 0


if __name__ == "__main__":
  import tyro

  sys.exit(tyro.cli(main))
