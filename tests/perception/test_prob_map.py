"""Probabilistic elevation map: hand-worked Kalman answers, gating, staleness, step, scrolling, bad input."""

import math
import threading

import numpy as np
import pytest

from omnistair.grid import GRID
from omnistair.perception.frames import FootFrame
from omnistair.perception.prob_map import ProbElevationMap, ProbMapCfg, measurement_variance

SENSOR = np.array([0.0, 0.0, 1.2])
BASE = np.array([0.0, 0.0, 0.78])
# A sensor model with r = 0.02^2 = 4e-4 m^2 for every point straight below the sensor.
VERTICAL = dict(range_sigma=0.02, beam_angle=0.0, beam_constant=0.0, attitude_sigma=0.0)


def plane_points(z_fn, n=20000, half=1.2, seed=0, cx=0.0, cy=0.0):
  rng = np.random.default_rng(seed)
  xy = rng.uniform(-half, half, size=(n, 2)) + [cx, cy]
  return np.column_stack([xy, z_fn(xy[:, 0], xy[:, 1])])


def below(x, y, z, sensor_z=1.2):
  """One point at (x, y, z) and the sensor origin straight above it."""
  return np.array([[x, y, z]]), np.array([x, y, sensor_z])


# ------------------------------------------------------------------ measurement model
def test_measurement_variance_hand_worked():
  cfg = ProbMapCfg()  # sigma_r 0.02, beam_angle 0.0026, attitude 0.002
  o = np.array([0.0, 0.0, 1.0])
  pts = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 1.0], [3.0, 0.0, -2.0]])
  r = measurement_variance(pts, o, cfg)
  # Straight down, d = 1: only the range noise projects on z.
  assert r[0] == pytest.approx(0.02 ** 2)
  # Horizontal beam, d = 3: across-beam (0.0026 * 3)^2 plus attitude (0.002 * 3)^2.
  assert r[1] == pytest.approx((0.0026 * 3) ** 2 + (0.002 * 3) ** 2)
  # 45 deg down, d = sqrt(18): half of each beam variance plus attitude at 3 m.
  d = math.sqrt(18.0)
  assert r[2] == pytest.approx(0.5 * 0.02 ** 2 + 0.5 * (0.0026 * d) ** 2 + (0.002 * 3) ** 2)
  # Ground from a 1.2 m high sensor: steep beams carry the range noise, grazing far ones the
  # angular noise, so the variance first falls (to a minimum near 2.5 m) and then grows.
  ground = np.column_stack([np.linspace(0.5, 6.0, 12), np.zeros(12), np.zeros(12)])
  r = measurement_variance(ground, [0, 0, 1.2], cfg)
  assert np.all(np.diff(r[:4]) < 0) and np.all(np.diff(r[5:]) > 0)
  assert r[-1] > r[4] * 2.5


def test_kernel_uses_the_documented_variance():
  m = ProbElevationMap()
  p = np.array([[1.01, 0.52, 0.1]])
  m.fuse(p, SENSOR, BASE, 1.0)
  h, v = m.cell(1.01, 0.52, 1.0)
  assert h == pytest.approx(0.1, abs=1e-6)
  assert v == pytest.approx(measurement_variance(p, SENSOR)[0], rel=1e-5)


# ------------------------------------------------------------------ Kalman fusion
def test_repeated_plane_converges_with_variance_r_over_k():
  m = ProbElevationMap(ProbMapCfg(process_noise=0.0, **VERTICAL))
  expected = {1: 4e-4, 2: 2e-4, 4: 1e-4, 10: 4e-5, 100: 9e-6}  # r / k, floored at min_variance
  last = math.inf
  for k in range(1, 101):
    pts, o = below(0.42, -0.13, 0.3)
    m.fuse(pts, o, BASE, 0.1 * k)
    h, v = m.cell(0.42, -0.13)
    assert h == pytest.approx(0.3, abs=1e-6)
    assert v <= last
    last = v
    if k in expected:
      assert v == pytest.approx(expected[k], rel=1e-5)


def test_noisy_plane_converges_to_its_height_with_shrinking_variance():
  m = ProbElevationMap(ProbMapCfg(process_noise=0.0))
  rng = np.random.default_rng(1)
  vs = []
  for k in range(20):
    p = plane_points(lambda x, y: 0.3 + rng.normal(0, 0.01, x.shape), n=15000, seed=k)
    m.fuse(p, SENSOR, BASE, 0.1 * (k + 1))
    lm = m.extract(FootFrame(0.0, 0.0, 0.0, 0.0), 0.1 * (k + 1))
    vs.append(float(np.median(lm.info["variance"][lm.valid])))
  assert lm.coverage == 1.0
  assert abs(float(np.mean(lm.height)) - 0.3) < 1e-3
  assert float(np.abs(lm.height - 0.3).max()) < 0.01
  assert np.all(np.diff(vs) <= 0) and vs[5] < vs[0] / 3
  assert vs[-1] == pytest.approx(ProbMapCfg().min_variance)  # the ETH floor


def test_process_noise_balances_fusion_at_a_steady_state():
  m = ProbElevationMap(ProbMapCfg(**VERTICAL))  # q dt = 1.8e-5 per frame, r = 4e-4 per frame
  for k in range(1, 201):
    m.fuse(*below(0.42, -0.13, 0.3), BASE, 0.1 * k)
  # v = 1 / (1 / (v + q dt) + 1 / r)  =>  v^2 + q dt v - q dt r = 0
  qdt, r = 1.8e-5, 4e-4
  v_ss = (-qdt + math.sqrt(qdt ** 2 + 4 * qdt * r)) / 2
  assert m.cell(0.42, -0.13)[1] == pytest.approx(v_ss, rel=1e-4)


def test_points_in_one_cell_fuse_as_inverse_variance_mean():
  m = ProbElevationMap(ProbMapCfg(**VERTICAL))
  pts = np.array([[0.41, -0.12, 0.29], [0.42, -0.13, 0.31], [0.43, -0.11, 0.30]])
  m.fuse(pts, [0.42, -0.12, 1.2], BASE, 1.0)
  h, v = m.cell(0.42, -0.12)
  r = measurement_variance(pts, [0.42, -0.12, 1.2], m.cfg)
  assert h == pytest.approx(float((pts[:, 2] / r).sum() / (1 / r).sum()), abs=1e-6)
  assert v == pytest.approx(float(1 / (1 / r).sum()), rel=1e-5)
  # A second frame: prior (h, v + q dt) fused with the new point, one Kalman step.
  p2, o2 = below(0.42, -0.12, 0.33)
  m.fuse(p2, o2, BASE, 1.5)
  v0 = v + m.cfg.process_noise * 0.5
  h2, v2 = m.cell(0.42, -0.12)
  assert v2 == pytest.approx(1 / (1 / v0 + 1 / 4e-4), rel=1e-5)
  assert h2 == pytest.approx((h / v0 + 0.33 / 4e-4) * v2, abs=1e-6)


def test_new_cell_keeps_the_upper_surface_of_a_frame():
  m = ProbElevationMap(ProbMapCfg(**VERTICAL))
  pts = np.array([[0.41, 0.01, 0.0], [0.42, 0.02, 0.0], [0.43, 0.03, 0.15], [0.44, 0.04, 0.16]])
  out = m.fuse(pts, [0.42, 0.02, 1.2], BASE, 1.0)
  assert out["gated"] == 2 and out["points_fused"] == 2
  h, _ = m.cell(0.42, 0.02)
  assert 0.15 < h < 0.16


# ------------------------------------------------------------------ gating
def test_single_high_outlier_after_convergence_is_gated():
  m = ProbElevationMap(ProbMapCfg(**VERTICAL))
  for k in range(1, 11):
    m.fuse(*below(0.42, -0.13, 0.3), BASE, 0.1 * k)
  h0, v0 = m.cell(0.42, -0.13, 1.1)
  out = m.fuse(*below(0.42, -0.13, 0.8), BASE, 1.1)
  assert out["gated"] == 1 and out["points_fused"] == 0
  assert m.stats["gated"] == 1
  h1, v1 = m.cell(0.42, -0.13, 1.1)
  assert h1 == pytest.approx(h0)
  assert v1 == pytest.approx(v0 + m.cfg.multi_height_noise, rel=1e-5)  # ETH multi-height noise
  lm = m.extract(FootFrame(0.0, 0.0, 0.0, 0.0), 1.1)
  i, j, _ = GRID.cell_index(0.42, -0.13)
  assert lm.valid[i, j] and lm.height[i, j] == pytest.approx(0.3, abs=1e-6)


def test_a_gate_of_k_sigma_on_the_innovation():
  cfg = ProbMapCfg(process_noise=0.0, **VERTICAL)
  for dz, gated in ((0.069, 0), (0.072, 1)):  # k sqrt(v0 + r) = 2.5 sqrt(4e-4 + 4e-4) = 0.0707
    m = ProbElevationMap(cfg)
    m.fuse(*below(0.42, -0.13, 0.3), BASE, 1.0)
    out = m.fuse(*below(0.42, -0.13, 0.3 - dz), BASE, 2.0)
    assert out["gated"] == gated


def test_a_persistent_change_invalidates_then_reinitialises_the_cell():
  m = ProbElevationMap()
  for k in range(1, 21):
    m.fuse(plane_points(lambda x, y: np.zeros_like(x), n=3000, half=0.3, seed=k), SENSOR, BASE, 0.1 * k)
  assert m.cell(0.1, 0.1)[0] == pytest.approx(0.0, abs=1e-6)
  box = lambda x, y: np.full_like(x, 0.2)  # a 0.2 m box appears: far outside every gate
  seen = []
  for k in range(21, 61):
    m.fuse(plane_points(box, n=3000, half=0.3, seed=k), SENSOR, BASE, 0.1 * k)
    seen.append(m.cell(0.1, 0.1)[0])
  assert abs(seen[0]) < 1e-6  # first gated
  assert seen[-1] == pytest.approx(0.2, abs=1e-6)  # multi-height noise + process noise reopened it
  assert m.stats["cells_invalidated"] > 0


# ------------------------------------------------------------------ staleness
def test_unobserved_cell_becomes_invalid_when_variance_exceeds_max():
  m = ProbElevationMap(ProbMapCfg(**VERTICAL))
  m.fuse(*below(0.42, -0.13, 0.3), BASE, 1.0)
  # v(t) = 4e-4 + 1.8e-4 (t - 1) > 9e-4  <=>  t - 1 > 2.78 s
  i, j, _ = GRID.cell_index(0.42, -0.13)
  frame = FootFrame(0.0, 0.0, 0.0, 0.0)
  lm = m.extract(frame, 1.0 + 2.70)
  assert lm.valid[i, j]
  assert lm.info["variance"][i, j] == pytest.approx(4e-4 + 1.8e-4 * 2.70, rel=1e-5)
  lm = m.extract(frame, 1.0 + 2.85)
  assert lm.invalid[i, j] and lm.height[i, j] == 0.0
  # A fusion elsewhere does not refresh it; a new observation re-initialises it.
  m.fuse(*below(-0.3, 0.2, 0.0), BASE, 5.0)
  assert m.extract(frame, 5.0).invalid[i, j]
  m.fuse(*below(0.42, -0.13, 0.25), BASE, 6.0)
  lm = m.extract(frame, 6.0)
  assert lm.valid[i, j] and lm.height[i, j] == pytest.approx(0.25, abs=1e-6)


def test_default_stale_time_of_a_converged_cell():
  cfg = ProbMapCfg(**VERTICAL)
  m = ProbElevationMap(cfg)
  pts, o = below(0.42, -0.13, 0.3)
  t_last = 10.0
  m.fuse(np.repeat(pts, 100, axis=0), o, BASE, t_last)  # v = 4e-4 / 100 -> floored at 9e-6
  assert m.cell(0.42, -0.13)[1] == pytest.approx(cfg.min_variance)
  stale = (cfg.max_variance - cfg.min_variance) / cfg.process_noise  # 4.95 s
  i, j, _ = GRID.cell_index(0.42, -0.13)
  frame = FootFrame(0.0, 0.0, 0.0, 0.0)
  assert m.extract(frame, t_last + stale - 0.05).valid[i, j]
  assert m.extract(frame, t_last + stale + 0.05).invalid[i, j]


# ------------------------------------------------------------------ foot-frame output
def test_step_of_known_height_in_the_28x20_output():
  m = ProbElevationMap()
  step = lambda x, y: np.where(x >= 0.2, 0.15, 0.0)  # riser on a cell boundary
  for k in range(3):
    m.fuse(plane_points(step, seed=k), SENSOR, BASE, 0.1 * (k + 1))
  xs = GRID.x_centers()
  lm = m.extract(FootFrame(0.0, 0.0, 0.05, 0.0), 0.3)
  assert lm.height.shape == (28, 20) and lm.height.dtype == np.float32
  assert lm.coverage == 1.0
  np.testing.assert_allclose(lm.height[xs > 0.2], 0.10, atol=1e-6)
  np.testing.assert_allclose(lm.height[xs < 0.2], -0.05, atol=1e-6)
  # Yawed by +90 deg the step lies to the right (-y) of the frame.
  ys = GRID.y_centers()
  lm = m.extract(FootFrame(0.0, 0.0, 0.0, math.pi / 2), 0.3)
  np.testing.assert_allclose(lm.height[:, ys < -0.2], 0.15, atol=1e-6)
  np.testing.assert_allclose(lm.height[:, ys > -0.2], 0.0, atol=1e-6)


def test_extraction_samples_the_nearest_cell_of_a_shifted_frame():
  m = ProbElevationMap()
  ramp = lambda x, y: 0.1 * np.floor(x / 0.05) * 0.05  # constant per odometry cell
  m.fuse(plane_points(ramp, n=40000, half=1.5), SENSOR, BASE, 0.1)
  f = FootFrame(0.3, -0.2, 0.02, 0.0)
  lm = m.extract(f, 0.1)
  world = f.to_world_xy(GRID.centers_xy())
  expect = 0.1 * np.floor(world[..., 0] / 0.05) * 0.05 - 0.02
  np.testing.assert_allclose(lm.height, expect, atol=1e-6)


# ------------------------------------------------------------------ rolling window
def test_window_scrolling_clears_cells():
  cfg = ProbMapCfg(size=2.0)  # 40 x 40 cells, base +- 1 m
  m = ProbElevationMap(cfg)
  patch = plane_points(lambda x, y: np.full_like(x, 0.1), n=2000, half=0.25, cx=-0.5)
  m.fuse(patch, SENSOR, BASE, 0.1)
  keep = np.array([[0.6, 0.0, 0.2]])
  m.fuse(keep, SENSOR, BASE, 0.2)
  assert m.cell(-0.5, 0.0)[0] == pytest.approx(0.1)
  moved = BASE + [0.8, 0.0, 0.0]  # window x in [-0.2, 1.8): the patch scrolls out, `keep` stays
  out = m.fuse(np.array([[1.5, 0.0, 0.0]]), SENSOR + [0.8, 0, 0], moved, 0.3)
  assert out["cells_scrolled_out"] > 0
  assert math.isnan(m.cell(-0.5, 0.0)[0])
  assert m.cell(0.6, 0.0)[0] == pytest.approx(0.2)
  # Coming back does not resurrect the cleared cells (their storage was recycled).
  m.fuse(np.array([[0.6, 0.5, 0.0]]), SENSOR, BASE, 0.4)
  lm = m.extract(FootFrame(-0.5, 0.0, 0.0, 0.0), 0.4)
  assert lm.coverage == 0.0
  assert m.cell(0.6, 0.0)[0] == pytest.approx(0.2)


def test_small_wrapping_window_matches_a_large_one():
  small, large = ProbElevationMap(ProbMapCfg(size=2.4)), ProbElevationMap(ProbMapCfg(size=20.0))
  stairs = lambda x, y: np.clip(np.floor((x + 2.0) / 0.3), 0, 20) * 0.1 + 0.02 * np.floor(y / 0.4)
  for k in range(40):  # drifts 3.5 m diagonally backwards through a 2.4 m window: many wraps
    base = BASE + [-0.09 * k, -0.05 * k, 0.0]
    p = plane_points(stairs, n=6000, half=0.9, seed=k, cx=base[0], cy=base[1])
    o = base + [0, 0, 0.45]
    small.fuse(p, o, base, 0.1 * (k + 1))
    large.fuse(p, o, base, 0.1 * (k + 1))
    f = FootFrame(base[0], base[1], 0.0, 0.4 * k)
    a, b = small.extract(f, 0.1 * (k + 1)), large.extract(f, 0.1 * (k + 1))
    np.testing.assert_array_equal(a.invalid, b.invalid)
    np.testing.assert_array_equal(a.height, b.height)
  assert a.coverage > 0.9


# ------------------------------------------------------------------ bad input
def test_nonfinite_points_are_dropped_and_counted():
  m = ProbElevationMap()
  p = np.array([[0.1, 0.1, np.nan], [np.inf, 0.0, 0.0], [0.2, -np.inf, 0.0], [0.3, 0.3, 0.05]])
  out = m.fuse(p, SENSOR, BASE, 0.1)
  assert out["dropped_nonfinite"] == 3 and out["points_fused"] == 1
  assert m.stats["dropped_nonfinite"] == 3 and m.stats["points_in"] == 4
  assert m.cell(0.3, 0.3)[0] == pytest.approx(0.05)


def test_empty_cloud_is_a_counted_noop():
  m = ProbElevationMap()
  m.fuse(np.array([[0.3, 0.3, 0.05]]), SENSOR, BASE, 0.1)
  for empty in (np.zeros((0, 3)), [], np.zeros((0, 3), np.float32)):
    out = m.fuse(empty, SENSOR, BASE + [0.5, 0, 0], 0.2)
    assert out["status"] == "empty"
  assert m.stats["empty_frames"] == 3 and m.stats["fused_frames"] == 1
  assert m.last_t == 0.1
  assert m.cell(0.3, 0.3)[0] == pytest.approx(0.05)


def test_points_beyond_range_and_outside_window_are_dropped():
  m = ProbElevationMap(ProbMapCfg(max_range=5.0, min_range=0.2))
  p = np.array([[0.0, 0.0, 1.15], [6.0, 0.0, 0.0], [3.9, 0.0, 0.0], [4.5, 0.0, 1.2], [0.3, 0.0, 0.0]])
  out = m.fuse(p, SENSOR, BASE, 0.1)
  # 0.05 m and 6.1 m away: range; 4.5 m ahead is in range but outside the 8 m window.
  assert out["dropped_range"] == 2 and out["dropped_outside"] == 1 and out["points_fused"] == 2
  assert m.stats["dropped_range"] == 2 and m.stats["dropped_outside"] == 1


def test_repeated_or_backward_timestamps_are_stale():
  m = ProbElevationMap()
  m.fuse(*below(0.3, 0.3, 0.05), BASE, 1.0)
  for t in (1.0, 0.5):
    out = m.fuse(*below(0.3, 0.3, 0.0), BASE, t)
    assert out["status"] == "stale"
  assert m.stats["stale_frames"] == 2 and m.stats["fused_frames"] == 1
  assert m.cell(0.3, 0.3)[0] == pytest.approx(0.05)


def test_nonfinite_pose_or_time_drops_the_frame():
  m = ProbElevationMap()
  p = np.array([[0.3, 0.3, 0.05]])
  cases = [(SENSOR, [np.nan, 0, 0.78], 1.0), ([0, np.inf, 1.2], BASE, 1.0), (SENSOR, BASE, np.nan),
           (None, BASE, 1.0), (SENSOR, None, 1.0), (SENSOR, [1e12, 0, 0], 1.0), (SENSOR, [0, 0], 1.0)]
  for o, b, t in cases:
    assert m.fuse(p, o, b, t)["status"] == "no_pose"
  assert m.stats["no_pose_frames"] == len(cases) and m.stats["fused_frames"] == 0
  lm = m.extract(FootFrame(0.0, 0.0, 0.0, 0.0), 1.0)
  assert lm.coverage == 0.0
  lm = m.extract(FootFrame(np.nan, 0.0, 0.0, 0.0), 1.0)
  assert lm.coverage == 0.0 and m.stats["no_pose_extractions"] == 1


def test_malformed_clouds_are_counted_not_raised():
  m = ProbElevationMap()
  for bad in (np.zeros((5, 2)), np.zeros(6), [["a", "b", "c"]], object()):
    assert m.fuse(bad, SENSOR, BASE, 1.0)["status"] == "bad_shape"
  assert m.stats["bad_frames"] == 4
  # float32, [N, 4] (xyz + intensity) and non-contiguous inputs are accepted.
  p = np.array([[0.3, 0.3, 0.05, 7.0]], np.float32)
  assert m.fuse(p, SENSOR, BASE, 1.0)["points_fused"] == 1
  assert m.fuse(np.asfortranarray(np.array([[0.3, 0.3, 0.05]] * 2)), SENSOR, BASE, 2.0)["points_fused"] == 2
  assert m.fuse(np.array([[0, 0, 0], [0.3, 0.3, 0.05]], np.int32)[1:], SENSOR, BASE, 3.0)["points_fused"] == 1


def test_huge_cloud_is_decimated_and_huge_coordinates_are_outside():
  m = ProbElevationMap(ProbMapCfg(max_points_per_frame=100_000, max_range=math.inf))
  p = plane_points(lambda x, y: np.zeros_like(x), n=1_000_000, half=3.0)
  p[::1000] = [1e300, -1e300, 0.0]
  out = m.fuse(p, SENSOR, BASE, 1.0)
  assert out["decimated_points"] == 900_000
  assert out["dropped_outside"] == 1000 and out["points_fused"] == 100_000 - 1000  # stride 10 keeps them
  assert m.extract(FootFrame(0.0, 0.0, 0.0, 0.0), 1.0).coverage > 0.9


def test_teleport_and_reset_clear_the_map():
  m = ProbElevationMap()
  m.fuse(plane_points(lambda x, y: np.zeros_like(x), n=5000), SENSOR, BASE, 0.1)
  out = m.fuse(np.array([[3.0, 0.0, 0.0]]), SENSOR + [2.0, 0, 0], BASE + [2.0, 0, 0], 0.2)
  assert out["status"] == "reset" and m.stats["resets"] == 1
  assert math.isnan(m.cell(0.1, 0.1)[0])
  m.reset()
  assert m.stats["resets"] == 2 and math.isnan(m.cell(3.0, 0.0)[0])
  lm = m.extract(FootFrame(0.0, 0.0, 0.0, 0.0), 0.3)
  assert lm.coverage == 0.0 and lm.info["status"] == "empty"


def test_memory_is_fixed_at_construction():
  m = ProbElevationMap()
  before = m.memory_bytes()
  for k in range(5):
    m.fuse(plane_points(lambda x, y: np.zeros_like(x), n=5000, seed=k), SENSOR, BASE + [0.3 * k, 0, 0],
           0.1 * (k + 1))
  assert m.memory_bytes() == before < 2_000_000


def test_concurrent_fuse_and_extract_see_whole_frames():
  m = ProbElevationMap()
  errors = []

  def fuser():
    try:
      for k in range(60):
        z = 0.1 if k % 2 else 0.2  # each frame re-initialises every cell at one height
        m.reset()
        m.fuse(plane_points(lambda x, y: np.full_like(x, z), n=8000, half=0.8, seed=k), SENSOR, BASE,
               0.1 * (k + 1))
    except Exception as e:  # pragma: no cover - reported below
      errors.append(e)

  th = threading.Thread(target=fuser)
  th.start()
  seen = set()
  while th.is_alive():
    lm = m.extract(FootFrame(0.0, 0.0, 0.0, 0.0), max(m.last_t, 0.0))
    vals = np.unique(lm.height[lm.valid])
    assert vals.size <= 1  # never half of one frame and half of another
    seen.update(np.round(vals.astype(np.float64), 3).tolist())
  th.join()
  assert not errors and seen <= {0.1, 0.2}


def test_warmup_leaves_the_map_untouched():
  m = ProbElevationMap()
  m.warmup()
  assert all(v == 0 for v in m.stats.values())
  assert m.last_t == -math.inf
