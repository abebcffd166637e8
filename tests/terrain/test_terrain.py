"""Terrain specs, validation messages, exact heights and curriculum ranges."""

import json
import math

import numpy as np
import pytest

from omnistair.terrain import curriculum
from omnistair.terrain.heights import height_at
from omnistair.terrain.spec_file import TerrainSpecError, load_terrain, parse_terrain, terrain_to_dict

STAIRS = {"type": "stairs", "origin": [1.0, 0.0], "yaw": 0.0, "width": 1.0,
          "treads": [0.3, 0.3, 1.0], "risers": [0.15, 0.15, 0.15]}


def test_stairs_heights_by_hand():
  spec = parse_terrain({"features": [STAIRS]})
  x = np.array([0.9, 1.05, 1.35, 1.65, 2.5, 2.7])
  np.testing.assert_allclose(height_at(spec, x, np.zeros_like(x)), [0, 0.15, 0.30, 0.45, 0.45, 0.0])
  assert height_at(spec, np.array([1.5]), np.array([0.6]))[0] == 0.0  # beside the flight


def test_descending_stairs_end_at_ground_and_rotate():
  d = dict(STAIRS, risers=[-0.1, -0.1, -0.1], yaw=math.pi / 2, origin=[0.0, 0.0], landing=0.5)
  spec = parse_terrain({"features": [d]})
  y = np.array([-0.25, 0.15, 0.45, 0.75, 1.2])
  np.testing.assert_allclose(height_at(spec, np.zeros_like(y), y), [0.3, 0.2, 0.1, 0.0, 0.0], atol=1e-12)


def test_slope_and_box():
  spec = parse_terrain({"features": [
    {"type": "slope", "origin": [0, 0], "yaw": 0, "length": 2.0, "width": 1.0, "angle": 0.2},
    {"type": "box", "center": [5, 5], "size": [1, 1], "height": 0.25}]})
  np.testing.assert_allclose(height_at(spec, np.array([1.0, 5.2]), np.array([0.0, 4.9])), [math.tan(0.2), 0.25])


@pytest.mark.parametrize("feat,msg", [
  ({"type": "stairs", "origin": [0, 0], "width": 1, "treads": [0.3], "risers": [0.1, 0.1]},
   "feature 0 (stairs): fields 'treads' and 'risers'"),
  ({"type": "stairs", "origin": [0, 0], "width": -1, "treads": [0.3], "risers": [0.1]},
   "feature 0 (stairs): field 'width'"),
  ({"type": "stairs", "origin": [0], "width": 1, "treads": [0.3], "risers": [0.1]},
   "feature 0 (stairs): field 'origin'"),
  ({"type": "slope", "origin": [0, 0], "length": 1, "width": 1}, "feature 0 (slope): missing field 'angle'"),
  ({"type": "box", "center": [0, 0], "size": [1, 1], "height": "tall"}, "feature 0 (box): field 'height'"),
  ({"type": "ramp"}, "feature 0: field 'type'"),
])
def test_validation_errors_name_feature_and_field(feat, msg):
  with pytest.raises(TerrainSpecError, match=msg.replace("(", r"\(").replace(")", r"\)")):
    parse_terrain({"features": [feat]})


def test_files_round_trip(tmp_path):
  spec = parse_terrain({"features": [STAIRS]})
  (tmp_path / "a.json").write_text(json.dumps(terrain_to_dict(spec)))
  assert load_terrain(tmp_path / "a.json").features == spec.features
  with pytest.raises(TerrainSpecError, match="not found"):
    load_terrain(tmp_path / "missing.yaml")


def test_curriculum_is_linear_in_level_and_within_paper_ranges():
  assert curriculum.riser_for_level(0) == 0.0 and math.isclose(curriculum.riser_for_level(9), 0.23)
  assert math.isclose(curriculum.slope_for_level(9), 0.4)
  d = np.diff([curriculum.riser_for_level(k) for k in range(10)])
  assert np.allclose(d, d[0])
  rng = np.random.default_rng(0)
  for fam in curriculum.FAMILIES:
    for lvl in (0, 5, 9):
      spec = curriculum.sample_terrain(fam, lvl, rng)
      for f in spec.stairs():
        assert all(0.25 <= t <= 0.6 for t in f.treads[:-1])
        assert all(abs(r) <= 0.23 + 1e-12 for r in f.risers)
