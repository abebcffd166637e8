"""fusion.fuse_points against a straightforward reference (plain Python, one return at a time in arrival order): on
random clouds with every kind of drop, merges, slot replacement and recycled columns, small ones (inserted in arrival
order) and large ones (inserted column by column), the slots and the counters are bit for bit the same."""

import math

import numpy as np
import pytest

from omnistair.perception import fusion

W, K, RES = 40, 4, 0.025  # a 1 m window of 40 x 40 columns with 4 slots each
MERGE_DZ, MAX_N, MIN_R2, MAX_R2 = 0.04, 8, 0.1 ** 2, 3.0 ** 2


def fuse_reference(pts, origin, t, cgx, cgy, state, t_expired, bx, by, soles_z, max_rise, slope2):
  """The rolling map's insertion rule (rolling_map module docstring), one return after the other.

  Arithmetic in the kernel's types: the coordinates in the cloud's dtype (a float32 cloud's slots are refined in
  float32), the parameters float64, as numpy scalars promote them."""
  col_gx, col_gy, slot_xyz, slot_t, slot_n = state
  bx, by, soles_z, max_rise, slope2, res = (np.float64(v) for v in (bx, by, soles_z, max_rise, slope2, RES))
  counts = [0, 0, 0, 0]  # nonfinite, out of range, overhead, outside
  for x, y, z in (tuple(p[:3]) for p in pts):
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
      counts[0] += 1
      continue
    r2 = (x - origin[0]) ** 2 + (y - origin[1]) ** 2 + (z - origin[2]) ** 2
    if r2 < MIN_R2 or r2 > MAX_R2:
      counts[1] += 1
      continue
    rise = z - soles_z
    if rise - max_rise > 0 and (rise - max_rise) ** 2 > slope2 * ((x - bx) ** 2 + (y - by) ** 2):
      counts[2] += 1
      continue
    gx, gy = math.floor(x / res), math.floor(y / res)
    if not (cgx - W // 2 <= gx < cgx - W // 2 + W and cgy - W // 2 <= gy < cgy - W // 2 + W):
      counts[3] += 1
      continue
    ix, iy = gx % W, gy % W
    if col_gx[ix, iy] != gx or col_gy[ix, iy] != gy:
      col_gx[ix, iy], col_gy[ix, iy] = gx, gy
      slot_t[ix, iy, :] = -np.inf
      slot_n[ix, iy, :] = 0
    live = [k for k in range(K) if slot_t[ix, iy, k] > t_expired]
    match = next((k for k in live if abs(slot_xyz[ix, iy, k, 2] - z) < MERGE_DZ), None)
    if match is None:
      oldest = min(range(K), key=lambda k: (slot_t[ix, iy, k], k))  # the first of the oldest
      slot_xyz[ix, iy, oldest] = (x, y, z)
      slot_t[ix, iy, oldest], slot_n[ix, iy, oldest] = t, 1
    else:
      n = np.int64(min(int(slot_n[ix, iy, match]) + 1, MAX_N))
      slot_n[ix, iy, match] = n
      for a, v in enumerate((x, y, z)):
        s = slot_xyz[ix, iy, match, a]
        slot_xyz[ix, iy, match, a] = s + (v - s) / n  # a running mean, stored as float32
      slot_t[ix, iy, match] = t
  return tuple(counts)


def _empty_state():
  return (np.full((W, W), fusion.EMPTY_KEY, np.int64), np.full((W, W), fusion.EMPTY_KEY, np.int64),
          np.zeros((W, W, K, 3), np.float32), np.full((W, W, K), -np.inf), np.zeros((W, W, K), np.int16))


def _cloud(rng, centre, n):
  """Returns around ``centre`` [2]: most on a few heights (merges), some spread (new slots), with NaN, inf,
  too near / too far, overhead and outside-window returns mixed in, in random order."""
  xy = centre + rng.uniform(-0.7, 0.7, (n, 2))  # past the 1 m window too
  z = rng.choice([0.0, 0.01, 0.15, 0.3], n) + rng.normal(0, 0.01, n)
  spread = rng.random(n) < 0.1
  z[spread] = rng.uniform(-0.5, 1.0, spread.sum())
  pts = np.column_stack([xy, z])
  k = rng.permutation(n)
  pts[k[:20], 2] = np.nan
  pts[k[20:30], 0] = np.inf
  pts[k[30:40], 1] = -np.inf
  pts[k[40:60]] = [centre[0], centre[1], 0.8]  # at the sensor: too near
  pts[k[60:80], :2] = centre + 5.0  # too far
  pts[k[80:200], 2] = rng.uniform(1.0, 2.5, 120)  # over the band near the base
  return pts


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_fused_slots_are_the_reference_ones(dtype):
  rng = np.random.default_rng(7)
  ours, ref = _empty_state(), _empty_state()
  centre = np.array([0.31, -0.42])
  t = 0.0
  small, large = 3000, fusion.SORTED_INSERT_MIN_POINTS + 1000
  for frame, n in enumerate([small, large, small, large, small, large, small, small]):
    t += 0.1
    if frame == 5:
      centre = centre + [0.43, 0.37]  # the window moves: columns are recycled to new places
    pts = _cloud(rng, centre, n).astype(dtype)
    origin = np.array([centre[0], centre[1], 0.8])
    cgx, cgy = math.floor(centre[0] / RES), math.floor(centre[1] / RES)
    t_exp = t - 0.35  # slots older than 3.5 frames are expired: replaced, never merged into
    args = (origin[0], origin[1], 0.8 - 0.78, 0.3, 0.9 ** 2)
    got = fusion.fuse_points(pts, origin, MIN_R2, MAX_R2, t, cgx, cgy, *ours, RES, MERGE_DZ, MAX_N, t_exp, *args)
    want = fuse_reference(pts, origin, t, cgx, cgy, ref, t_exp, *args)
    assert got == want
    assert want[0] == 40 and want[1] >= 40 and want[2] > 0 and want[3] > 0  # every drop is exercised
  for a, b in zip(ours, ref):
    np.testing.assert_array_equal(a, b)
  assert (ours[4] > 1).sum() > 500 and (ours[4] == MAX_N).any()  # merges, up to the cap
  assert np.isfinite(ours[3]).all(axis=2).sum() > 100  # full columns: the oldest slot was replaced


def test_a_cloud_with_no_kept_return_changes_nothing():
  ours = _empty_state()
  pts = np.array([[np.nan, 0, 0], [0, 0, 100.0]])
  got = fusion.fuse_points(pts, np.zeros(3), MIN_R2, MAX_R2, 1.0, 0, 0, *ours, RES, MERGE_DZ, MAX_N, 0.0,
                            0.0, 0.0, 0.0, math.inf, 0.81)
  assert got == (1, 1, 0, 0)
  for a, b in zip(ours, _empty_state()):
    np.testing.assert_array_equal(a, b)
  empty = np.zeros((0, 3))
  assert fusion.fuse_points(empty, np.zeros(3), MIN_R2, MAX_R2, 1.0, 0, 0, *ours, RES, MERGE_DZ, MAX_N, 0.0,
                             0.0, 0.0, 0.0, math.inf, 0.81) == (0, 0, 0, 0)
