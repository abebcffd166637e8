"""The joint-torque weight: the registered tasks train with one that leaves tracking the main reward;
Table I's printed -0.2 stays an option (docs/loco.md, "Rewards")."""

import pytest

import mjlab  # noqa: F401
from mjlab.tasks.registry import load_env_cfg
from omnistair.tasks import TASK_IDS
from omnistair.tasks.stairs_env_cfg import (
  JOINT_TORQUE_WEIGHT,
  REWARD_WEIGHTS,
  TABLE1_JOINT_TORQUE_WEIGHT,
  make_stairs_env_cfg,
)

TRACKING = ("linear_vel_tracking", "angular_vel_tracking")


def test_registered_tasks_default_to_the_weight_that_trains_and_table1_is_an_option():
  assert JOINT_TORQUE_WEIGHT == -2e-5 and TABLE1_JOINT_TORQUE_WEIGHT == -0.2
  assert REWARD_WEIGHTS["joint_torques"] == JOINT_TORQUE_WEIGHT
  for task in TASK_IDS:
    for play in (False, True):
      assert load_env_cfg(task, play=play).rewards["joint_torques"].weight == JOINT_TORQUE_WEIGHT, (task, play)
  printed = make_stairs_env_cfg(joint_torques_weight=TABLE1_JOINT_TORQUE_WEIGHT).rewards
  assert printed["joint_torques"].weight == -0.2
  # Only that weight changes.
  default = make_stairs_env_cfg().rewards
  assert {k: t.weight for k, t in printed.items() if k != "joint_torques"} == \
         {k: t.weight for k, t in default.items() if k != "joint_torques"}


@pytest.mark.slow
def test_at_the_standing_pose_the_tracking_terms_dominate_the_torque_term():
  """4 robots held at the default pose by the PD actuators (zero actions) on flat ground, standing
  commands, no pushes, 0.8 s after settling. Hand-worked: tracking pays at most 5 + 5 per step (they
  sway a little, so somewhat less); gravity held at hips, knees and ankles makes ||tau||^2 several
  hundred N^2 m^2, so -2e-5 x ||tau||^2 is ~1e-2, under 1 % of the tracking terms, while Table I's
  printed -0.2 x ||tau||^2 is ~1e2, more than both tracking terms together."""
  from omnistair.tasks.standing import standing_rewards

  r = standing_rewards("Omnistair-Stairs-Unitree-G1", num_envs=4, settle_steps=10, steps=40)
  assert not r["terminated"]
  assert r["weights"]["joint_torques"] == JOINT_TORQUE_WEIGHT
  tracking, tau_sq, total = r["tracking"], r["tau_sq"], r["total"]
  torque = r["terms"]["joint_torques"]
  for b in range(4):
    assert 7.0 < tracking[b] <= 10.0, tracking  # near 5 + 5: standing still on a zero command
    assert 200.0 < tau_sq[b] < 3000.0, tau_sq  # a G1 standing on its legs, not falling or in the air
    assert abs(torque[b]) < 1e-2 * tracking[b], (torque, tracking)
    assert TABLE1_JOINT_TORQUE_WEIGHT * tau_sq[b] < -tracking[b], (tau_sq, tracking)  # as printed: worse
    assert total[b] > 0.5 * tracking[b], (total, tracking)  # standing pays; tracking is most of it
