"""The whole simulated front end on a known step: the raw map matches the ground truth."""

import numpy as np

from omnistair.sim.motion import Route, Segment
from omnistair.sim.pipeline import MappingSim, PipelineCfg, generate_frames
from omnistair.terrain.spec_file import parse_terrain

STEP = parse_terrain({"features": [
  {"type": "stairs", "origin": [1.0, 0.0], "width": 2.0, "treads": [0.3, 1.5], "risers": [0.15, 0.15]}]})


def test_walking_toward_a_step_maps_it_with_centimetre_error():
  sim = MappingSim(STEP, PipelineCfg(with_baseline=True), seed=0)
  route = Route((-1.5, 0.0), 0.0, (Segment(0.5, gait=False), Segment(4.5, vx=0.5)))  # ends at x = 0.75
  steps = list(sim.run(route))
  last = steps[-1]
  lm = last.local
  assert lm.coverage > 0.7
  err = np.abs(lm.height - last.gt)[lm.valid]
  assert np.median(err) < 0.02
  # the first riser (0.15 m) lies ahead of the robot at x = 1.0 - 0.75 = 0.25 m in the foot frame
  xs = np.linspace(-0.675, 0.675, 28)
  ahead = lm.valid & (xs[:, None] > 0.35) & (xs[:, None] < 0.5)
  assert np.all(np.abs(lm.height[ahead] - 0.15) < 0.04)
  assert last.baseline is not None and last.baseline.coverage > 0.3
  assert sim.self_filtered > 0, "the robot's own body must occlude / return"


def test_generate_frames_is_deterministic_for_a_seed():
  a = [f.raw for f in generate_frames(STEP, seed=3, n_frames=3)]
  b = [f.raw for f in generate_frames(STEP, seed=3, n_frames=3)]
  assert len(a) == 3
  for x, y in zip(a, b):
    np.testing.assert_array_equal(x, y)


def test_generated_routes_keep_cliffs_out_of_view():
  from omnistair.sim.pipeline import MAX_DROP
  from omnistair.terrain.curriculum import sample_terrain

  spec = sample_terrain("stairs_up", 9, np.random.default_rng(0))  # 6 risers of 0.23 m: a 1.38 m block
  frames = list(generate_frames(spec, seed=2, n_frames=20))
  assert frames[0].info["route_ok"]
  for f in frames:
    assert max(np.abs(np.diff(f.gt, axis=0)).max(), np.abs(np.diff(f.gt, axis=1)).max()) <= MAX_DROP


def test_noiseless_sensing_maps_a_flat_floor_exactly():
  from omnistair.sim.pipeline import noiseless_sensing

  flat = parse_terrain({"features": []})
  lidar, odom = noiseless_sensing()
  frames = list(generate_frames(flat, seed=1, n_frames=3, lidar_cfg=lidar, odom_cfg=odom))
  noisy = list(generate_frames(flat, seed=1, n_frames=3))
  for f, g in zip(frames, noisy):
    valid = ~f.invalid
    assert valid.sum() >= 20  # the head-mounted sensor's blind disc leaves most of a flat map empty
    np.testing.assert_allclose(f.raw[valid], 0.0, atol=1e-4)  # the floor is at the foot frame's z = 0
    assert np.abs(g.raw[~g.invalid]).max() > 1e-3  # the default sensor does have noise


def test_walk_in_ends_at_the_spawn_pose():
  import math

  from omnistair.sim.motion import sample_route
  from omnistair.sim.pipeline import WALK_IN_SPEED, walk_in

  rng = np.random.default_rng(4)
  start, seg = walk_in(rng, (1.0, 2.0), math.pi / 2, 2.5)
  speed = math.hypot(seg.vx, seg.vy)
  assert WALK_IN_SPEED[0] <= speed <= WALK_IN_SPEED[1] and seg.wz == 0.0 and seg.duration == 2.5
  assert abs(math.dist(start, (1.0, 2.0)) - speed * 2.5) < 1e-12
  s = sample_route(Route(start, math.pi / 2, (seg, Segment(0.5, gait=False))), 0.02)
  np.testing.assert_allclose(s.xy[125], (1.0, 2.0), atol=1e-9)  # t = 2.5 s: at the spawn pose
  # heading pi/2: a body-frame forward walk (vx > 0) moves +y in the world
  np.testing.assert_allclose(s.xy[1] - s.xy[0], 0.02 * np.array([-seg.vy, seg.vx]), atol=1e-12)


def test_walk_in_warmup_records_a_filled_map_where_a_cold_start_has_none():
  flat = parse_terrain({"features": []})
  cold, warm = [], []
  for seed in range(6):
    cold.append((~next(iter(generate_frames(flat, seed=seed, n_frames=1))).invalid).mean())
    warm.append((~next(iter(generate_frames(flat, seed=seed, n_frames=1, walk_in_warmup=True))).invalid).mean())
  # walking >= 0.75 m in brings the ground under the robot into view before recording starts
  assert min(warm) > 0.25 and np.mean(warm) > 2 * np.mean(cold)
  assert min(cold) < 0.05  # a cold start can begin with an empty map (the sensor's blind disc)
