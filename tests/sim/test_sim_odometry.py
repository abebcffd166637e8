"""DLIO-like drifting odometry: determinism, zero-noise identity, random-walk statistics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from omnistair.perception.frames import quat_to_mat, yaw_from_quat, yaw_to_quat
from omnistair.sim.odometry import DriftingOdometry, OdometryCfg, mat_to_quat

ZERO = OdometryCfg(pos_rw=0.0, z_rw=0.0, yaw_rw=0.0, pos_noise=0.0, yaw_noise=0.0, rp_noise=0.0)


def _walk(odo: DriftingOdometry, n: int, dt: float = 0.01, v: float = 0.5, yaw_rate: float = 0.0):
  est, true = [], []
  for k in range(n):
    t = k * dt
    p = np.array([v * t, 0.1 * math.sin(t), 0.78])
    q = yaw_to_quat(yaw_rate * t)
    e, eq = odo.update(t, p, q)
    est.append(np.concatenate([e, [yaw_from_quat(eq)]]))
    true.append(np.concatenate([p, [yaw_rate * t]]))
  return np.asarray(est), np.asarray(true)


def test_deterministic_for_a_seed():
  a, _ = _walk(DriftingOdometry(OdometryCfg(), np.random.default_rng(5)), 500)
  b, _ = _walk(DriftingOdometry(OdometryCfg(), np.random.default_rng(5)), 500)
  c, _ = _walk(DriftingOdometry(OdometryCfg(), np.random.default_rng(6)), 500)
  np.testing.assert_array_equal(a, b)
  assert np.abs(a - c).max() > 0


def test_zero_drift_is_ground_truth():
  odo = DriftingOdometry(ZERO, np.random.default_rng(0))
  est, true = _walk(odo, 300, yaw_rate=0.3)
  np.testing.assert_allclose(est, true, atol=1e-9)
  np.testing.assert_allclose(odo.odom_T_world(), np.eye(4), atol=1e-9)


def test_random_walk_growth():
  """Drift std after T s is rate * sqrt(T) (200 independent runs, stationary robot)."""
  cfg = OdometryCfg(pos_rw=0.01, z_rw=0.004, yaw_rw=0.002, pos_noise=0.0, yaw_noise=0.0, rp_noise=0.0)
  T, dt = 16.0, 0.1
  errs = []
  for seed in range(200):
    odo = DriftingOdometry(cfg, np.random.default_rng(seed))
    for k in range(int(T / dt) + 1):
      e, q = odo.update(k * dt, np.array([1.0, 2.0, 0.8]), np.array([1.0, 0, 0, 0]))
    errs.append(np.concatenate([e - [1.0, 2.0, 0.8], [yaw_from_quat(q)]]))
  std = np.asarray(errs).std(axis=0)
  expect = np.array([cfg.pos_rw, cfg.pos_rw, cfg.z_rw, cfg.yaw_rw]) * math.sqrt(T)
  np.testing.assert_allclose(std, expect, rtol=0.2)


def test_yaw_drift_rotates_motion():
  cfg = OdometryCfg(pos_rw=0.0, z_rw=0.0, yaw_rw=0.02, pos_noise=0.0, yaw_noise=0.0, rp_noise=0.0)
  odo = DriftingOdometry(cfg, np.random.default_rng(1))
  est, true = _walk(odo, 2000, v=0.6)
  # lengths of displacements are kept (a rotation), so the position error comes from heading only
  step_est = np.linalg.norm(np.diff(est[:, :3], axis=0), axis=1)
  step_true = np.linalg.norm(np.diff(true[:, :3], axis=0), axis=1)
  np.testing.assert_allclose(step_est, step_true, atol=1e-12)
  assert np.abs(est[-1, :2] - true[-1, :2]).max() > 1e-3


def test_odom_T_world_maps_true_to_estimate():
  odo = DriftingOdometry(OdometryCfg(pos_rw=0.05, yaw_rw=0.05), np.random.default_rng(2))
  _walk(odo, 200, yaw_rate=0.2)
  p, q = np.array([0.3, -0.2, 0.9]), yaw_to_quat(0.4)
  e, eq = odo.update(2.5, p, q)
  pos, mat = odo.world_to_odom(p, quat_to_mat(q))
  np.testing.assert_allclose(pos, e, atol=1e-12)
  np.testing.assert_allclose(mat, quat_to_mat(eq), atol=1e-9)


def test_repeated_or_backward_time_adds_no_drift():
  cfg = OdometryCfg(pos_noise=0.0, yaw_noise=0.0, rp_noise=0.0)
  odo = DriftingOdometry(cfg, np.random.default_rng(3))
  p = np.array([0.0, 0.0, 0.8])
  odo.update(0.0, p, np.array([1.0, 0, 0, 0]))
  e1, _ = odo.update(1.0, p, np.array([1.0, 0, 0, 0]))
  e2, _ = odo.update(1.0, p, np.array([1.0, 0, 0, 0]))
  e3, _ = odo.update(0.5, p, np.array([1.0, 0, 0, 0]))
  np.testing.assert_array_equal(e1, e2)
  np.testing.assert_array_equal(e1, e3)
  assert odo.t == 1.0


@pytest.mark.parametrize("yaw", [0.0, 1.0, -2.5, math.pi])
def test_mat_to_quat_roundtrip(yaw):
  q = yaw_to_quat(yaw)
  q = q if q[0] >= 0 else -q
  np.testing.assert_allclose(mat_to_quat(quat_to_mat(q)), q, atol=1e-12)
