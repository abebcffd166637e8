"""Where structures stand (terrain.footprints): posts and legs by hand, and the cells they occupy."""

import math

import numpy as np
import pytest

from omnistair.terrain.footprints import StandingPart, all_standing_parts, cells_on_parts, standing_parts
from omnistair.terrain.spec import TerrainSpec
from omnistair.terrain.spec_file import parse_terrain


def _spec(*features):
  return parse_terrain({"features": list(features)})


def test_handrail_posts_stand_on_the_walkable_surface_under_them():
  spec = _spec({"type": "stairs", "origin": [1.5, -1.0], "width": 2.0, "treads": [0.3, 1.0], "risers": [0.2, 0.2]},
               {"type": "handrail", "start": [0.0, 0.0, 0.9], "end": [2.0, 0.0, 0.9]})
  parts = all_standing_parts(spec)
  # 2 m at 1 m spacing: posts at x = 0, 1, 2; the last one on the second tread (0.4 m)
  assert [p.name for p in parts] == ["post0", "post1", "post2"]
  np.testing.assert_allclose([(p.x, p.y, p.bottom, p.top) for p in parts],
                             [(0, 0, 0, 0.9), (1, 0, 0, 0.9), (2, 0, 0.4, 0.9)])
  assert all(p.radius == 0.025 for p in parts)


def test_a_post_whose_rail_is_below_the_surface_is_left_out():
  spec = _spec({"type": "box", "center": [2.0, 0.0], "size": [0.5, 0.5], "height": 1.0},
               {"type": "handrail", "start": [0.0, 0.0, 0.9], "end": [2.0, 0.0, 0.9], "post_spacing": 2.0})
  assert [(p.name, p.x) for p in all_standing_parts(spec)] == [("post0", 0.0)]


def test_table_legs_and_door_frame_posts_by_hand():
  walkable = TerrainSpec(())
  table = _spec({"type": "table", "center": [1.0, 2.0], "size": [1.6, 0.8], "height": 0.75}).features[0]
  legs = standing_parts(table, walkable)
  # legs 50 mm square in the corners, up to the underside of the 40 mm top
  np.testing.assert_allclose(sorted((p.x, p.y) for p in legs),
                             [(0.225, 1.625), (0.225, 2.375), (1.775, 1.625), (1.775, 2.375)])
  assert all(p.radius is None and p.half == (0.025, 0.025) and p.bottom == 0 and p.top == pytest.approx(0.71)
             for p in legs)
  door = _spec({"type": "door_frame", "center": [0.0, 0.0], "yaw": math.pi / 2, "width": 1.0,
                "height": 2.1}).features[0]
  posts = standing_parts(door, walkable)
  # crossed along +y: the posts' centres 0.5 + 0.05 m to either side along x
  np.testing.assert_allclose([(p.x, p.y) for p in posts], [(-0.55, 0.0), (0.55, 0.0)], atol=1e-12)
  assert [p.top for p in posts] == [2.1, 2.1] and posts[0].half == (0.05, 0.05)
  slab = _spec({"type": "slab", "center": [0, 0], "size": [1, 1], "bottom": 3.0}).features[0]
  assert standing_parts(slab, walkable) == []


def test_cells_a_disc_occupies():
  disc = StandingPart("post0", 0.05, 0.0, 0.0, 1.0, radius=0.03)
  centres = np.array([[0.0, 0.0], [0.05, 0.0], [0.1, 0.0], [0.05, 0.05], [0.1, 0.05], [0.15, 0.0]])
  # the cell of the centre; the cells beside it reach to 0.025 m of the centre (< 0.03); the diagonal
  # cell's nearest corner is 0.0354 m away; the cell two over, 0.075 m
  assert cells_on_parts([disc], centres, 0.0, 0.025).tolist() == [True, True, True, True, False, False]
  touching = StandingPart("post0", 0.05, 0.0, 0.0, 1.0, radius=0.025)
  assert cells_on_parts([touching], centres, 0.0, 0.025).tolist() == [False, True, False, False, False, False]


def test_cells_a_box_occupies_turned_or_not():
  square = StandingPart("leg0", 0.0, 0.0, 0.0, 1.0, half=(0.025, 0.025))
  centres = np.array([[0.05, 0.0], [0.049, 0.0], [0.06, 0.0], [0.061, 0.0]])
  assert cells_on_parts([square], centres, 0.0, 0.025).tolist() == [False, True, False, False]
  diamond = StandingPart("leg0", 0.0, 0.0, 0.0, 1.0, half=(0.025, 0.025), yaw=math.pi / 4)
  # its corner reaches 0.025 * sqrt(2) = 0.03536 m along x: into the cell spanning 0.035-0.085, not 0.036-0.086
  assert cells_on_parts([diamond], centres, 0.0, 0.025).tolist() == [True, True, True, False]
  # cells turned with it: aligned again, a cell 0.05 m along the common diagonal only shares an edge
  d = np.array([math.cos(math.pi / 4), math.sin(math.pi / 4)])
  assert cells_on_parts([diamond], np.stack([0.05 * d, 0.049 * d]), math.pi / 4, 0.025).tolist() == [False, True]
  # a long thin box turned 90 degrees: 0.01 m across x, 0.2 m along y
  bar = StandingPart("post0", 0.0, 0.0, 0.0, 1.0, half=(0.1, 0.005), yaw=math.pi / 2)
  assert cells_on_parts([bar], np.array([[0.0, 0.12], [0.0, 0.13], [0.029, 0.0], [0.031, 0.0]]), 0.0,
                        0.025).tolist() == [True, False, True, False]
