"""Scene geoms of see-through treads and structures, checked with rays worked out by hand."""

import mujoco
import numpy as np
import pytest

from omnistair.sim.scene import build_scene, grating_bar_offsets, structure_geom_ids, terrain_geom_ids
from omnistair.terrain.spec_file import parse_terrain

SPEC = parse_terrain({"features": [
  {"type": "stairs", "origin": [1.0, 0.0], "width": 0.3, "treads": [0.25, 0.25, 0.6], "risers": [0.18, 0.18, 0.18],
   "tread_kind": "grated"},  # bars 5 mm wide at a 30 mm pitch, 30 mm deep
  {"type": "stairs", "origin": [1.0, 2.0], "width": 0.6, "treads": [0.25, 0.6], "risers": [0.18, 0.18],
   "tread_kind": "open", "tread_thickness": 0.04},
  {"type": "slab", "center": [0.0, -2.0], "size": [2.0, 2.0], "bottom": 3.0, "thickness": 0.3},
  {"type": "table", "center": [-2.0, 0.0], "size": [1.0, 0.6], "height": 0.75},
  {"type": "door_frame", "center": [-2.0, 2.0], "width": 0.9, "height": 2.1},
  {"type": "handrail", "start": [3.0, -1.0, 0.9], "end": [5.0, -1.0, 0.9]},
  {"type": "stairs", "origin": [3.0, 2.0], "width": 1.0, "treads": [0.3, 0.3, 1.0], "risers": [0.17, 0.17, 0.17],
   "start_height": 2.5, "overhead": True, "tread_kind": "open"},
]}, name="structures")
UP, DOWN = np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -1.0])
X, Y = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])


@pytest.fixture(scope="module")
def scene():
  model = build_scene(SPEC)
  data = mujoco.MjData(model)
  mujoco.mj_kinematics(model, data)
  return model, data


def _ray(scene, p, d) -> float:
  """Distance to the first static group-0 geom from p along d (-1: no hit)."""
  model, data = scene
  gid = np.zeros(1, np.int32)
  return mujoco.mj_ray(model, data, np.asarray(p, float), np.asarray(d, float), np.array([1, 0, 0, 0, 0, 0], np.uint8),
                       1, -1, gid)


def test_grating_bars_are_centred_at_the_pitch():
  # (0.3 - 0.005) / 0.03 = 9.8: ten bars, centres 15 mm either side of the centre line
  np.testing.assert_allclose(grating_bar_offsets(0.3, 0.005, 0.03), (np.arange(10) - 4.5) * 0.03)


def test_a_ray_down_through_a_grated_tread_hits_a_bar_top_or_the_floor_through_a_gap(scene):
  assert 2.0 - _ray(scene, (1.125, 0.015, 2.0), DOWN) == pytest.approx(0.18)  # bar 5 (v 12.5-17.5 mm)
  assert 2.0 - _ray(scene, (1.125, 0.0, 2.0), DOWN) == pytest.approx(0.0)  # the gap between bars 4 and 5
  assert 2.0 - _ray(scene, (1.375, 0.045, 2.0), DOWN) == pytest.approx(0.36)  # tread 1, bar 6
  assert 2.0 - _ray(scene, (1.375, 0.03, 2.0), DOWN) == pytest.approx(0.0)  # nothing under a tread
  assert 0.05 + _ray(scene, (1.125, 0.015, 0.05), UP) == pytest.approx(0.15)  # a bar is 30 mm deep
  assert _ray(scene, (0.8, 0.0, 0.09), X) == -1  # open risers: under the bars, straight through


def test_open_treads_are_slabs_with_open_risers(scene):
  assert 2.0 - _ray(scene, (1.1, 2.0, 2.0), DOWN) == pytest.approx(0.18)
  assert 0.05 + _ray(scene, (1.1, 2.0, 0.05), UP) == pytest.approx(0.14)
  assert _ray(scene, (0.8, 2.0, 0.1), X) == -1


def test_a_ray_up_under_a_slab_hits_its_bottom(scene):
  assert _ray(scene, (0.0, -2.0, 0.5), UP) == pytest.approx(2.5)
  assert _ray(scene, (0.0, -2.0, 5.0), DOWN) == pytest.approx(1.7)  # its top at 3.3 m


def test_table_door_handrail_and_overhead_flight(scene):
  assert 2.0 - _ray(scene, (-2.0, 0.0, 2.0), DOWN) == pytest.approx(0.75)  # the table top
  assert _ray(scene, (-2.0, 0.0, 0.1), UP) == pytest.approx(0.61)  # its underside at 0.71 m
  assert _ray(scene, (-3.0, 0.275, 0.3), X) == pytest.approx(0.5)  # a leg, 50 mm square in the corner
  assert _ray(scene, (-2.0, 2.0, 1.0), Y) == pytest.approx(0.45)  # a post beside the 0.9 m opening
  assert 5.0 - _ray(scene, (-2.0, 2.0, 5.0), DOWN) == pytest.approx(2.2)  # the lintel's top
  assert 2.0 - _ray(scene, (3.5, -1.0, 2.0), DOWN) == pytest.approx(0.925)  # the rail (radius 25 mm)
  assert _ray(scene, (4.0, -1.5, 0.5), Y) == pytest.approx(0.475)  # the post at 1 m spacing
  assert _ray(scene, (3.15, 2.0, 0.5), UP) == pytest.approx(2.13)  # the overhead tread's underside
  assert 5.0 - _ray(scene, (3.15, 2.0, 5.0), DOWN) == pytest.approx(2.67)


def test_structures_collide_with_nothing_and_treads_do(scene):
  model, _ = scene
  ids = structure_geom_ids(model)
  names = {model.geom(i).name for i in ids}
  assert {"structure2_slab", "structure3_top", "structure3_leg0", "structure4_lintel", "structure5_rail",
          "structure5_post1", "structure6_tread0"} <= names
  assert not any(n.startswith("terrain") for n in names)
  walk = np.setdiff1d(terrain_geom_ids(model), ids)
  assert "terrain0_tread0_bar5" in {model.geom(i).name for i in walk}
  assert (model.geom_contype[walk] == 1).all() and (model.geom_contype[ids] == 0).all()
