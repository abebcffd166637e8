"""Dense unsafe stepping penalty on constructed scenes, answers worked out by hand."""

import math

import numpy as np
import pytest
import torch

from omnistair.tasks.heightfield import from_function
from omnistair.tasks.safety import (
  FootstepHazardCounter, SoleCfg, UnsafeSteppingCfg, UnsafeSteppingPenalty, collision_penalty, collision_term,
  edge_penalty, edge_points, edge_term, patch_offsets, riser_contact, sobel_gradient, sole_points,
  unsafe_stepping_penalty, unsupported_fraction,
)

CFG = UnsafeSteppingCfg()
RISER = 0.15


def step_up_at(x_edge: float, riser: float = RISER):
  """Flat ground, then a riser at x = x_edge climbing along +x."""
  return from_function(lambda x, y: np.where(x >= x_edge, riser, 0.0), (-2, 2), (-2, 2), 0.01)


def colli(hf, foot_x, vx, vy=0.0, foot_z=0.0):
  foot_xy = torch.tensor([[[foot_x, 0.0]]])
  vel = torch.tensor([[[vx, vy]]])
  return float(collision_term(hf, foot_xy, torch.tensor([[foot_z]]), vel, CFG))


def test_collision_hand_value():
  # Foot centre 0.1 m before the riser, moving at 0.5 m/s straight at it. The nearest obstacle
  # sample on the central ray is the first multiple of 0.025 m past the edge: d = 0.1 m.
  # p = 0.5, d_colli = 1 - 0.1 / 0.25 = 0.6 -> r = -0.3.
  hf = step_up_at(0.1)
  assert colli(hf, 0.0, 0.5) == pytest.approx(-0.5 * (1 - 0.1 / CFG.d_unsafe), abs=1e-4)


def test_collision_grows_with_speed_and_closeness():
  hf = step_up_at(0.15)
  slow, fast = colli(hf, 0.0, 0.3), colli(hf, 0.0, 0.8)
  assert slow < 0 and fast < slow
  far, near = colli(hf, -0.05, 0.5), colli(hf, 0.05, 0.5)  # 0.2 m and 0.1 m from the riser
  assert far < 0 and near < far


def test_collision_zero_cases():
  hf = step_up_at(0.1)
  assert colli(hf, 0.0, -0.5) == 0.0  # moving away
  assert colli(hf, -0.3, 0.5) == 0.0  # 0.4 m away: beyond d_unsafe
  assert colli(hf, 0.0, 0.0, 0.5) == 0.0  # moving parallel to the riser: outside the 30 deg cone
  assert colli(hf, 0.0, 0.5, foot_z=RISER + 0.05) == 0.0  # foot lifted above the step


def test_collision_slope_below_eps_gives_zero():
  ang = 0.4  # the steepest curriculum slope, starting at x = 0.1
  hf = from_function(lambda x, y: np.clip(x - 0.1, 0, None) * math.tan(ang), (-2, 2), (-2, 2), 0.01)
  assert colli(hf, 0.0, 0.5) == 0.0
  # Same obstacle distance on a riser is penalized: the slope test is what separates them.
  assert colli(step_up_at(0.1), 0.0, 0.5) < 0.0


def test_collision_penalty_formula_direct():
  v = torch.tensor([[[0.6, 0.0]]])
  d = torch.tensor([[[0.1, 0.1]]])  # 45 deg off the velocity
  found = torch.tensor([[True]])
  r = collision_penalty(v, d, found, torch.tensor([[5.0]]), CFG)
  dist = math.hypot(0.1, 0.1)
  assert float(r) == pytest.approx(-(0.6 * 0.1 / dist) * (1 - dist / CFG.d_unsafe), rel=1e-5)
  assert float(collision_penalty(v, d, found, torch.tensor([[0.5]]), CFG)) == 0.0


def patch_with_edge(x_edge: float, upper_ahead: bool, foot_on_upper: bool, riser: float = RISER):
  """Local foot patch with a step edge at x = x_edge (patch frame); sole resting on its side."""
  off = patch_offsets(CFG)
  x = off[..., 0]
  high = x >= x_edge if upper_ahead else x < x_edge
  patch = torch.where(high, torch.tensor(riser), torch.tensor(0.0)).view(1, 1, *x.shape)
  foot_z = torch.tensor([[riser if foot_on_upper else 0.0]])
  return patch, foot_z


def test_edge_ascending_front_penalized_rear_not():
  cmd = torch.tensor([[0.7, 0.0]])
  # Ascending (+x uphill): the sole sits on the upper tread. Edge 6 cm ahead of the sole centre
  # (front half; most of the sole hangs over the lower tread) -> negative; behind -> 0.
  front, fz = patch_with_edge(0.06, upper_ahead=True, foot_on_upper=True)
  r_front = float(edge_penalty(front, fz, cmd, CFG))
  assert r_front < 0.0
  # e_c is the centroid of the Sobel edge cells (two columns straddling x = 0.06): x = 0.06.
  assert r_front == pytest.approx(-0.06, abs=0.011)
  rear, fz = patch_with_edge(-0.06, upper_ahead=True, foot_on_upper=True)
  assert float(edge_penalty(rear, fz, cmd, CFG)) == 0.0


def test_edge_descending_flips():
  cmd = torch.tensor([[0.7, 0.0]])
  # Descending (+x downhill): the sole on the upper tread; edge behind the centre (rear half,
  # the sole sticks out over the drop) -> negative; edge ahead (toes over) -> 0.
  rear, fz = patch_with_edge(-0.06, upper_ahead=False, foot_on_upper=True)
  assert float(edge_penalty(rear, fz, cmd, CFG)) < 0.0
  front, fz = patch_with_edge(0.06, upper_ahead=False, foot_on_upper=True)
  assert float(edge_penalty(front, fz, cmd, CFG)) == 0.0
  # Walking backwards (command -x) with +x uphill is descending w.r.t. the command: the edge at
  # x = +0.06 is behind the motion, the sole centre hangs over the drop -> penalized; the edge
  # at x = -0.06 leaves the centre on the tread -> 0.
  back = torch.tensor([[-0.7, 0.0]])
  centre_off, fz = patch_with_edge(0.06, upper_ahead=True, foot_on_upper=True)
  assert float(edge_penalty(centre_off, fz, back, CFG)) < 0.0
  centre_on, fz = patch_with_edge(-0.06, upper_ahead=True, foot_on_upper=True)
  assert float(edge_penalty(centre_on, fz, back, CFG)) == 0.0


def test_edge_zero_cases():
  cmd = torch.tensor([[0.7, 0.0]])
  flat = torch.zeros(1, 1, *patch_offsets(CFG).shape[:2])
  assert float(edge_penalty(flat, torch.tensor([[0.0]]), cmd, CFG)) == 0.0  # no edge points
  front, _ = patch_with_edge(0.06, upper_ahead=True, foot_on_upper=True)
  high = torch.tensor([[RISER + CFG.d_min + 0.01]])
  assert float(edge_penalty(front, high, cmd, CFG)) == 0.0  # foot higher than d_min
  half = torch.tensor([[RISER + CFG.d_min / 2]])
  full = float(edge_penalty(front, torch.tensor([[RISER]]), cmd, CFG))
  assert float(edge_penalty(front, half, cmd, CFG)) == pytest.approx(full / 2, rel=1e-5)
  # A slope of 0.4 rad under the foot is no edge.
  x = patch_offsets(CFG)[..., 0]
  slope = (x * math.tan(0.4)).view(1, 1, *x.shape)
  assert float(edge_penalty(slope, torch.tensor([[0.2]]), cmd, CFG)) == 0.0


def test_edge_term_world_frame_yaw():
  # Robot heading +y (yaw 90 deg), stairs climbing along world +y, command forward.
  hf = from_function(lambda x, y: np.where(y >= 0.06, RISER, 0.0), (-2, 2), (-2, 2), 0.005)
  foot_xy = torch.tensor([[[0.0, 0.0]]])
  r = edge_term(hf, foot_xy, torch.tensor([[RISER]]), torch.tensor([math.pi / 2]), torch.tensor([[0.7, 0.0]]), CFG)
  assert float(r) < 0.0
  # Facing -y (descending), sole centre on the upper tread 6 cm past the edge: safe -> 0.
  on_tread = torch.tensor([[[0.0, 0.12]]])
  r = edge_term(hf, on_tread, torch.tensor([[RISER]]), torch.tensor([-math.pi / 2]), torch.tensor([[0.7, 0.0]]), CFG)
  assert float(r) == 0.0
  # Same heading with the centre over the drop (edge behind the motion) -> penalized.
  r = edge_term(hf, foot_xy, torch.tensor([[RISER]]), torch.tensor([-math.pi / 2]), torch.tensor([[0.7, 0.0]]), CFG)
  assert float(r) < 0.0


def test_vectorized_over_envs_and_feet():
  hf = step_up_at(0.1)
  foot_xy = torch.tensor([[[0.0, 0.0], [0.0, 0.2]], [[-0.5, 0.0], [0.0, -0.2]]])
  vel = torch.tensor([[[0.5, 0.0], [1.0, 0.0]], [[0.5, 0.0], [-0.5, 0.0]]])
  r = collision_term(hf, foot_xy, torch.zeros(2, 2), vel, CFG)
  assert r.shape == (2, 2)
  assert r[0, 0] < 0 and r[0, 1] < r[0, 0] and r[1, 0] == 0 and r[1, 1] == 0


def test_hazard_sole_support_and_counter():
  cfg = SoleCfg()
  hf = step_up_at(0.0)
  site = torch.tensor([[[0.05, 0.0, RISER], [-0.05, 0.0, RISER]]])  # centre 5 cm past / before the edge
  pts = sole_points(site, torch.zeros(1, 2), cfg)
  frac = unsupported_fraction(site[..., 2], hf.sample(pts), cfg.support_tol)
  # 7 points along x at -0.1..0.1 step 1/30: x = 0.05 + {-.1,-.067,-.033,0,...} -> 2 of 7 rows off.
  assert float(frac[0, 0]) == pytest.approx(2 / 7)
  assert float(frac[0, 1]) == pytest.approx(5 / 7)
  normal = torch.tensor([[[[1.0, 0.0, 0.0]], [[0.0, 0.0, 1.0]]]])
  riser = riser_contact(normal, torch.ones(1, 2, 1), cfg.riser_normal_z)
  assert riser.tolist() == [[True, False]]
  counter = FootstepHazardCounter(1, 2, "cpu", cfg)
  counter.update(torch.tensor([[False, False]]), riser, frac)  # riser touched during swing
  counter.update(torch.tensor([[True, True]]), torch.tensor([[False, False]]), frac)
  assert counter.steps.tolist() == [[1.0, 1.0]]
  assert counter.riser.tolist() == [[1.0, 0.0]]
  assert counter.edge.tolist() == [[0.0, 1.0]]
  assert counter.hazards.tolist() == [[1.0, 1.0]]
  counter.update(torch.tensor([[True, False]]), torch.tensor([[False, False]]), torch.zeros(1, 2))
  assert counter.hazards.tolist() == [[1.0, 1.0]] and counter.steps.tolist() == [[2.0, 1.0]]


# ----------------------------------------------------------------------------------------------
# The fused evaluator the env uses gives the reference functions' values, bit for bit.


def _stairs_and_slope(x, y):
  return (0.17 * np.floor(np.abs(x) / 0.31) + 0.05 * np.sin(y)
          + np.where((x > 1) & (y > 1), np.clip(x - 1, 0, None) * 0.4, 0.0))


def test_sample_is_floor_and_take_of_the_padded_raster():
  hf = from_function(_stairs_and_slope, (-4, 4), (-3, 3), 0.02)
  xy = torch.rand(5000, 2, generator=torch.Generator().manual_seed(1)) * 12 - 6
  xy[:3] = torch.tensor([[-4.0, -3.0], [3.99, 2.99], [-4.0001, 0.0]])  # cell borders, just outside
  nx, ny = hf.shape
  i = torch.floor((xy[:, 0] - hf.x0) / hf.resolution).clamp(-1, nx).long() + 1
  j = torch.floor((xy[:, 1] - hf.y0) / hf.resolution).clamp(-1, ny).long() + 1
  pad = torch.nn.functional.pad(hf.data, (1, 1, 1, 1), value=hf.fill_value)
  assert torch.equal(hf.sample(xy), pad[i, j])
  assert torch.equal(hf.sample(torch.tensor([[float("inf"), 0.0], [0.0, -float("inf")]])), torch.zeros(2))
  h = hf.resolution
  ex, ey = torch.tensor([h, 0.0]), torch.tensor([0.0, h])
  gx = (hf.sample(xy + ex) - hf.sample(xy - ex)) / (2 * h)
  gy = (hf.sample(xy + ey) - hf.sample(xy - ey)) / (2 * h)
  assert torch.equal(hf.slope(xy), torch.sqrt(gx * gx + gy * gy))


def test_a_step_of_known_height_gives_the_sobel_magnitude_worked_out_by_hand():
  # Riser h between the patch columns at x = 0.05 and 0.07 (edge at 0.06): on both columns the central
  # difference across the step is h in each of the three Sobel rows, so gx = (h + 2h + h) / (8 * 0.02)
  # = h / 0.04 and gy = 0; every other cell is flat (0, 0).
  for riser in (0.02, 0.03, 0.15):
    patch, _ = patch_with_edge(0.06, upper_ahead=True, foot_on_upper=True, riser=riser)
    gx, gy = sobel_gradient(patch, CFG.patch_resolution)
    x = patch_offsets(CFG)[1:-1, 1:-1, 0]
    on_step = (x - 0.06).abs() < 0.015  # the columns at x = 0.05 and 0.07
    assert int(on_step.sum()) == 2 * x.shape[1]
    assert torch.allclose(gx[0, 0][on_step], torch.tensor(riser / 0.04), rtol=1e-6)  # float32 rounding
    assert not gx[0, 0][~on_step].any() and not gy.any()


def test_cells_clearly_above_the_edge_threshold_are_edges_and_cells_below_are_not():
  # CFG.edge_threshold = 0.6: magnitudes 0.5 (0.3, 0.4), 0.59 and 0 are not edges; 0.61, 0.7 (0.42, 0.56),
  # 0.75 (the 3 cm step above) and 3.75 (the 15 cm riser) are, whatever the sign of the gradient
  gx = torch.tensor([0.3, 0.59, 0.0, -0.61, 0.42, 0.0, 3.75])
  gy = torch.tensor([0.4, 0.0, 0.0, 0.0, -0.56, 0.75, 0.0])
  assert edge_points(gx, gy, CFG.edge_threshold).tolist() == [0, 0, 0, 1, 1, 1, 1]
  # a 2 cm step (magnitude 0.5) makes no edge point and no penalty; a 3 cm step (0.75) is penalized at its
  # two columns, centroid x = 0.06 ahead of the sole
  cmd = torch.tensor([[0.7, 0.0]])
  for riser, penalty in ((0.02, 0.0), (0.03, -0.06)):
    patch, fz = patch_with_edge(0.06, upper_ahead=True, foot_on_upper=True, riser=riser)
    gx, gy = sobel_gradient(patch, CFG.patch_resolution)
    assert int(edge_points(gx, gy, CFG.edge_threshold).sum()) == (0 if penalty == 0 else 2 * gx.shape[-1])
    assert float(edge_penalty(patch, fz, cmd, CFG)) == pytest.approx(penalty, abs=1e-6)


@pytest.mark.parametrize("res", [0.02, 0.05])
def test_fused_penalty_equals_reference(res):
  hf = from_function(_stairs_and_slope, (-4, 4), (-3, 3), res)
  pen = UnsafeSteppingPenalty(CFG)
  g = torch.Generator().manual_seed(2)
  nonzero = 0
  for b in (1, 7, 16):
    for _ in range(20):
      foot_xy = torch.rand(b, 2, 2, generator=g) * 6 - 3
      ground = torch.from_numpy(_stairs_and_slope(foot_xy[..., 0].numpy(), foot_xy[..., 1].numpy())).float()
      foot_z = ground + torch.rand(b, 2, generator=g) * 0.12 - 0.02
      vel = torch.randn(b, 2, 2, generator=g) * 0.6
      vel[0, 0] = 0.0  # a foot at rest
      yaw = torch.rand(b, generator=g) * 2 * math.pi - math.pi
      cmd = torch.randn(b, 2, generator=g) * 0.6
      cmd[0] = 0.0  # standing command
      ref = unsafe_stepping_penalty(hf, foot_xy, foot_z, vel, yaw, cmd, CFG)
      out = pen(hf, foot_xy, foot_z, vel, yaw, cmd)
      for a, o in zip(ref, out):  # the same torch ops on the same data in one process: bit for bit
        assert torch.equal(a, o)
      nonzero += int((ref[1] != 0).sum() + (ref[2] != 0).sum())
  assert nonzero > 100  # both terms were exercised
