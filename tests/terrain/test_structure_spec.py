"""Terrain specs with structures (slab, handrail, table, door frame, overhead flight) and see-through treads."""

import warnings
from pathlib import Path

import numpy as np
import pytest

import omnistair.terrain
from omnistair.errors import InputWarning
from omnistair.terrain.ground_truth import ground_truth_map
from omnistair.perception.frames import FootFrame
from omnistair.terrain.heights import feature_height, height_at
from omnistair.terrain.spec import DoorFrame, Handrail, Slab, Stairs, Table, is_structure
from omnistair.terrain.spec_file import TerrainSpecError, load_terrain, parse_terrain, terrain_to_dict

COURSES = Path(omnistair.terrain.__file__).parent / "courses"
FLIGHT = {"type": "stairs", "origin": [1.0, 0.0], "width": 1.0, "treads": [0.25, 0.25, 1.0],
          "risers": [0.18, 0.18, 0.18]}
SLAB = {"type": "slab", "center": [0.0, 0.0], "size": [4.0, 3.0], "bottom": 3.0}
RAIL = {"type": "handrail", "start": [0.7, 0.6, 0.9], "end": [2.0, 0.6, 1.44]}
TABLE = {"type": "table", "center": [-1.5, 1.0], "size": [1.2, 0.6], "height": 0.75}
DOOR = {"type": "door_frame", "center": [-1.0, 0.0], "width": 0.9, "height": 2.1}
OVERHEAD = {**FLIGHT, "origin": [0.5, -0.3], "overhead": True, "start_height": 2.5, "tread_kind": "open"}


def test_every_new_feature_parses_and_round_trips():
  spec = parse_terrain({"features": [{**FLIGHT, "tread_kind": "grated"}, SLAB, RAIL, TABLE, DOOR, OVERHEAD,
                                     {**FLIGHT, "origin": [5, 0], "tread_kind": "open", "tread_thickness": 0.05}]})
  kinds = [type(f) for f in spec.features]
  assert kinds == [Stairs, Slab, Handrail, Table, DoorFrame, Stairs, Stairs]
  assert spec.features[0].tread_kind == "grated" and spec.features[0].bar_pitch == 0.03  # defaults
  assert spec.features[1].thickness == 0.3 and spec.features[3].thickness == 0.04
  assert spec.features[6].tread_thickness == 0.05
  assert [is_structure(f) for f in spec.features] == [False, True, True, True, True, True, False]
  assert len(spec.stairs()) == 2 and len(spec.structures()) == 5
  assert parse_terrain(terrain_to_dict(spec)) == spec


def test_a_solid_flight_dict_has_no_new_keys():
  """Specs and dataset metadata written before see-through treads existed keep the same dict."""
  d = terrain_to_dict(parse_terrain({"features": [FLIGHT]}))["features"][0]
  assert set(d) == {"origin", "yaw", "width", "treads", "risers", "start_height", "landing", "type"}


def test_shipped_structure_courses_load_without_warnings():
  with warnings.catch_warnings():
    warnings.simplefilter("error")
    hall = load_terrain(COURSES / "hall.yaml")
    grated = load_terrain(COURSES / "grated_stairs.yaml")
  assert {f.type for f in hall.structures()} == {"slab", "door_frame", "table", "handrail", "stairs"}
  assert grated.stairs()[0].tread_kind == "grated" and grated.stairs()[0].risers[0] == 0.18


@pytest.mark.parametrize("feature,message", [
  ({**SLAB, "botom": 3.0}, r"feature 0 \(slab\): unknown field 'botom' \(did you mean 'bottom'\?\)"),
  ({k: v for k, v in SLAB.items() if k != "bottom"}, r"missing field 'bottom'"),
  ({**SLAB, "size": [4.0, -1.0]}, r"field 'size' must be positive"),
  ({**SLAB, "thickness": 0}, r"field 'thickness' must be > 0"),
  ({**RAIL, "start": [0.7, 0.6]}, r"field 'start' must be a list of three finite numbers"),
  ({**RAIL, "end": [0.7, 0.6, 1.2]}, r"'start' and 'end' must be apart horizontally"),
  ({**RAIL, "start": [0.7, 0.6, -0.1]}, r"the rail must be above the ground"),
  ({**RAIL, "post_spacing": -1}, r"field 'post_spacing' must be > 0"),
  ({**RAIL, "radios": 0.02}, r"unknown field 'radios' \(did you mean 'radius'\?\)"),
  ({**TABLE, "thickness": 0.8}, r"field 'thickness' \(0.8\) must be below 'height' \(0.75\)"),
  ({**TABLE, "leg_size": 0.4}, r"field 'leg_size' \(0.4\) must be at most half"),
  ({**TABLE, "hieght": 0.7}, r"unknown field 'hieght' \(did you mean 'height'\?\)"),
  ({**DOOR, "width": 0}, r"field 'width' must be > 0"),
  ({**DOOR, "yaw": "north"}, r"field 'yaw' must be a finite number"),
  ({**FLIGHT, "tread_kind": "grate"}, r"field 'tread_kind' must be one of solid, open, grated; got 'grate' "
                                      r"\(did you mean 'grated'\?\)"),
  ({**FLIGHT, "bar_pitch": 0.03}, r"field 'bar_pitch' applies to tread_kind grated only \(tread_kind is 'solid'\)"),
  ({**FLIGHT, "tread_kind": "grated", "tread_thickness": 0.04}, r"field 'tread_thickness' applies to tread_kind open"),
  ({**FLIGHT, "tread_kind": "grated", "bar_width": 0.03}, r"'bar_width' \(0.03\) must be below 'bar_pitch' \(0.03\)"),
  ({**FLIGHT, "tread_kind": "grated", "bar_depth": 0}, r"field 'bar_depth' must be > 0"),
  ({**FLIGHT, "tread_kind": "open", "tread_thickness": -0.04}, r"field 'tread_thickness' must be > 0"),
  ({**FLIGHT, "overhead": "yes"}, r"field 'overhead' must be true or false"),
  ({**FLIGHT, "overheda": True}, r"unknown field 'overheda' \(did you mean 'overhead'\?\)"),
  ({"type": "ceiling", "center": [0, 0]}, r"field 'type' must be one of stairs, slope, box, slab, handrail"),
])
def test_bad_fields_are_errors_naming_the_field(feature, message):
  with pytest.raises(TerrainSpecError, match=message):
    parse_terrain({"features": [feature]})


@pytest.mark.parametrize("feature,message", [
  ({**SLAB, "bottom": 1.2}, r"field 'bottom' is 1.2 m, below 1.5 m"),
  ({**DOOR, "height": 1.0}, r"field 'height' is 1 m, below 1.5 m"),
  ({**TABLE, "height": 75, "thickness": 4}, r"field 'height' is 75 m, outside 0.3-1.2 m"),
  ({**OVERHEAD, "start_height": 0.5}, r"overhead flight's underside at 0.46 m, below 1.5 m"),
  ({**FLIGHT, "tread_kind": "grated", "bar_width": 5, "bar_pitch": 30}, r"field 'bar_pitch' is 30 m, above 0.1 m"),
])
def test_implausible_structures_warn(feature, message):
  with pytest.warns(InputWarning, match=rf"feature 0 \({feature['type']}\): {message}"):
    parse_terrain({"features": [feature]})


def test_the_ground_truth_is_the_walkable_surface_only():
  """Hand-worked: grated treads read their tops (0.18, 0.36, 0.54); under the slab, the table, the
  door frame and the overhead flight the floor is 0; the rail's posts stand on the flight."""
  spec = parse_terrain({"features": [{**FLIGHT, "tread_kind": "grated"}, SLAB, RAIL, TABLE, DOOR, OVERHEAD]})
  x = np.array([1.1, 1.35, 1.6, 0.0, -1.5, -1.0, 0.7, 1.8, -0.5])
  y = np.array([0.0, 0.2, -0.4, 0.0, 1.0, 0.0, -0.3, 0.4, 0.0])
  np.testing.assert_array_equal(height_at(spec, x, y), [0.18, 0.36, 0.54, 0.0, 0.0, 0.0, 0.0, 0.54, 0.0])
  for f in spec.structures():
    assert np.isneginf(feature_height(f, x, y)).all()
  # the same map as the flight alone, wherever the frame is
  alone = parse_terrain({"features": [FLIGHT]})
  for frame in (FootFrame(0.8, 0.1, 0.0, 0.3), FootFrame(1.3, 0.0, 0.18, 0.0), FootFrame(-1.2, 0.8, 0.0, 2.0)):
    np.testing.assert_array_equal(ground_truth_map(spec, frame), ground_truth_map(alone, frame))
