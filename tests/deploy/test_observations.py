"""Observations per term as mjlab assembles them, targets from actions, joints mapped by name."""

import math

import numpy as np
import pytest

from g1_policy import g1_values, write_policy
from omnistair.deploy.policy import PolicyMetadataError, PolicyRunner

J = 29
UPRIGHT = np.array([1.0, 0.0, 0.0, 0.0])


def _inputs(r, q=None, qd=None, quat=UPRIGHT, gyro=(0.0, 0.0, 0.0), cmd=(0.0, 0.0, 0.0), hmap=None):
  q = r.default_pose if q is None else q
  qd = np.zeros(J) if qd is None else qd
  hmap = np.zeros((28, 20)) if hmap is None else hmap
  return r.inputs(q, qd, np.asarray(quat, float), np.asarray(gyro, float), np.asarray(cmd, float), hmap)


def test_actor_vector_layout_and_values(policy_file):
  r = PolicyRunner(policy_file)
  q = r.default_pose + 0.01 * np.arange(J)
  qd = -0.1 * np.arange(J)
  # base rolled by +90 deg about x: gravity (0, 0, -1) in the base frame is (0, -1, 0)
  quat = np.array([math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0])
  out = r.step(_inputs(r, q, qd, quat, gyro=(0.1, 0.2, 0.3), cmd=(0.5, -0.2, 0.1)))
  o = out.observations["actor"]
  assert o.dtype == np.float32 and o.shape == (96,)
  np.testing.assert_allclose(o[0:3], [0.1, 0.2, 0.3], atol=1e-7)
  np.testing.assert_allclose(o[3:6], [0.0, -1.0, 0.0], atol=1e-7)
  np.testing.assert_allclose(o[6:9], [0.5, -0.2, 0.1], atol=1e-7)
  np.testing.assert_allclose(o[9:38], 0.01 * np.arange(J), atol=1e-6)
  np.testing.assert_allclose(o[38:67], -0.1 * np.arange(J), atol=1e-6)
  np.testing.assert_array_equal(o[67:96], 0.0)  # last action after reset


def test_clip_then_scale(tmp_path):
  v = g1_values()
  cmd = v["deploy.observations"]["actor"][2]
  cmd["clip"], cmd["scale"] = [-0.5, 0.5], [2.0, 3.0, 4.0]
  r = PolicyRunner(write_policy(tmp_path / "p.onnx", v))
  o = r.step(_inputs(r, cmd=(1.0, -0.2, -3.0))).observations["actor"]
  # clip first: (0.5, -0.2, -0.5), then scale: (1.0, -0.6, -2.0); scale first then clip would give (0.5, -0.5, -0.5)
  np.testing.assert_allclose(o[6:9], [1.0, -0.6, -2.0], atol=1e-6)


def test_map_history_oldest_first_and_reset_fills_with_first_frame(policy_file):
  r = PolicyRunner(policy_file)
  maps = [np.full((28, 20), 0.1 * (k + 1)) for k in range(7)]
  hist = r.step(_inputs(r, hmap=maps[0])).observations["actor_map"]
  np.testing.assert_allclose(hist, 0.1, atol=1e-7)  # the first frame fills all five slots
  for k in range(1, 7):
    hist = r.step(_inputs(r, hmap=maps[k])).observations["actor_map"]
  np.testing.assert_allclose(hist[:, 0, 0], [0.3, 0.4, 0.5, 0.6, 0.7], atol=1e-6)  # oldest first
  r.reset()
  hist = r.step(_inputs(r, hmap=np.full((28, 20), 2.0))).observations["actor_map"]
  np.testing.assert_array_equal(hist, 1.0)  # refilled by the first frame, clamped by height_map's clip


def test_flattened_history_is_frame_major(tmp_path):
  v = g1_values()
  v["deploy.observations"]["actor"][0]["history_length"] = 3  # gyro, flattened: [g_t-2, g_t-1, g_t]
  w = np.zeros((102, J), np.float32)
  r = PolicyRunner(write_policy(tmp_path / "p.onnx", v, weight=w, obs_dim=102))
  for k in range(4):
    o = r.step(_inputs(r, gyro=(k, 10 + k, 20 + k))).observations["actor"]
  np.testing.assert_allclose(o[:9], [1, 11, 21, 2, 12, 22, 3, 13, 23])


def test_last_action_and_targets(tmp_path):
  w = np.zeros((96, J), np.float32)
  w[6, :] = 1.0  # action_i = command vx
  r = PolicyRunner(write_policy(tmp_path / "p.onnx", weight=w))
  out = r.step(_inputs(r, cmd=(0.4, 0.0, 0.0)))
  np.testing.assert_allclose(out.action, 0.4, atol=1e-7)
  np.testing.assert_allclose(out.targets, r.default_pose + 0.4 * r.joints.to_robot(r.spec.action_scale), atol=1e-6)
  nxt = r.step(_inputs(r)).observations["actor"]
  np.testing.assert_allclose(nxt[67:96], 0.4, atol=1e-7)  # the previous raw action


def test_action_clip(tmp_path):
  v = g1_values()
  v["deploy.action_clip"] = 0.3
  w = np.zeros((96, J), np.float32)
  w[6, :] = 1.0
  r = PolicyRunner(write_policy(tmp_path / "p.onnx", v, weight=w))
  out = r.step(_inputs(r, cmd=(0.9, 0.0, 0.0)))
  np.testing.assert_allclose(out.action, 0.3, atol=1e-7)
  np.testing.assert_allclose(r.step(_inputs(r)).observations["actor"][67:96], 0.3, atol=1e-7)


def test_joints_mapped_by_name_not_position(tmp_path):
  w = np.zeros((96, J), np.float32)
  w[9:38, :] = np.eye(J)  # action_i = joint_pos_rel_i
  path = write_policy(tmp_path / "p.onnx", weight=w)
  plain = PolicyRunner(path)
  names = list(plain.spec.joint_names)
  perm = np.random.default_rng(0).permutation(J)
  robot_names = tuple(names[i] for i in perm)
  shuffled = PolicyRunner(path, robot_joint_names=robot_names)
  q_policy = plain.spec.default_joint_pos + 0.02 * np.arange(J)
  a = plain.step(_inputs(plain, q=q_policy))
  b = shuffled.step(_inputs(shuffled, q=q_policy[perm]))  # the robot reports in its own order
  np.testing.assert_array_equal(a.observations["actor"], b.observations["actor"])
  np.testing.assert_allclose(b.targets, a.targets[perm])  # handed back in the robot's order
  assert b.targets[list(robot_names).index("left_knee_joint")] == pytest.approx(
    a.targets[names.index("left_knee_joint")])


def test_robot_joints_must_be_the_policys(policy_file):
  names = list(PolicyRunner(policy_file).spec.joint_names)
  with pytest.raises(PolicyMetadataError, match="missing on the robot: \\['left_knee_joint'\\]"):
    PolicyRunner(policy_file, robot_joint_names=tuple(n for n in names if n != "left_knee_joint"))
