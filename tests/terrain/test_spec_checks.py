"""Terrain spec files: unknown fields, malformed files and implausible values."""

import json
import warnings
from pathlib import Path

import pytest

import omnistair.terrain
from omnistair.errors import InputWarning
from omnistair.terrain.spec_file import TerrainSpecError, load_terrain, parse_terrain, terrain_to_dict

DEMO_COURSE = Path(omnistair.terrain.__file__).parent / "courses" / "demo.yaml"
STAIRS = {"type": "stairs", "origin": [1.0, 0.0], "yaw": 0.5, "width": 1.5, "treads": [0.3, 0.3, 1.0],
          "risers": [0.15, 0.15, 0.15]}


def test_an_unknown_field_names_itself_and_the_nearest_known_one():
  bad = {k: v for k, v in STAIRS.items() if k != "yaw"} | {"yow": 0.5}
  with pytest.raises(TerrainSpecError, match=r"feature 0 \(stairs\): unknown field 'yow' \(did you mean 'yaw'\?\)"):
    parse_terrain({"features": [bad]})
  with pytest.raises(TerrainSpecError, match=r"unknown field 'hight' \(did you mean 'height'\?\)"):
    parse_terrain({"features": [{"type": "box", "center": [0, 0], "size": [1, 1], "hight": 0.2}]})
  with pytest.raises(TerrainSpecError, match=r"unknown field 'zzz'; the fields are origin, yaw, length"):
    parse_terrain({"features": [{"type": "slope", "origin": [0, 0], "length": 1, "width": 1, "angle": 0.1,
                                 "zzz": 1}]})
  with pytest.raises(TerrainSpecError, match=r"top level: unknown field 'feature' \(did you mean 'features'\?\)"):
    parse_terrain({"features": [], "feature": [STAIRS]}, source="course.yaml")
  with pytest.raises(TerrainSpecError, match=r"got 'stair' \(did you mean 'stairs'\?\)"):
    parse_terrain({"features": [{**STAIRS, "type": "stair"}]})


def test_the_yaw_of_a_correct_file_is_used(tmp_path):
  (tmp_path / "c.json").write_text(json.dumps({"features": [STAIRS]}))
  assert load_terrain(tmp_path / "c.json").stairs()[0].yaw == 0.5


def test_malformed_files_are_errors_naming_the_file_and_line(tmp_path):
  bad = tmp_path / "course.yaml"
  bad.write_text("features:\n  - type: stairs\n    origin: [1.0, 0.0\n    width: 1.5\n")
  with pytest.raises(TerrainSpecError, match=rf"{bad}: malformed YAML at line 4"):
    load_terrain(bad)
  bad_json = tmp_path / "course.json"
  bad_json.write_text('{"features": [}')
  with pytest.raises(TerrainSpecError, match=rf"{bad_json}: malformed JSON at line 1, column 15"):
    load_terrain(bad_json)
  binary = tmp_path / "course.yml"
  binary.write_bytes(b"\xff\xfe\x00features")
  with pytest.raises(TerrainSpecError, match=rf"{binary}: cannot be read as UTF-8 text"):
    load_terrain(binary)
  with pytest.raises(TerrainSpecError, match="not a file"):
    load_terrain(tmp_path)
  (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
  with pytest.raises(TerrainSpecError, match=r"list.yaml: top level must be a mapping"):
    load_terrain(tmp_path / "list.yaml")
  (tmp_path / "typo.yaml").write_text("features:\n  - type: stairs\n    origin: [0, 0]\n    yow: 1\n")
  with pytest.raises(TerrainSpecError, match=r"typo.yaml: feature 0 \(stairs\): unknown field 'yow'"):
    load_terrain(tmp_path / "typo.yaml")


@pytest.mark.parametrize("feature,message", [
  ({**STAIRS, "risers": [0.6, 0.15, 0.15]}, r"field 'risers\[0\]' is 0.6 m, above 0.5 m"),
  ({**STAIRS, "risers": [0.15, -15.0, 0.15], "start_height": 20.0}, r"field 'risers\[1\]' is -15 m, above 0.5 m"),
  ({**STAIRS, "treads": [0.3, 0.05, 1.0]}, r"field 'treads\[1\]' is 0.05 m, below 0.1 m"),
  ({"type": "slope", "origin": [0, 0], "length": 1, "width": 1, "angle": 0.9}, r"field 'angle' is 0.9 rad"),
])
def test_implausible_values_warn(feature, message):
  with pytest.warns(InputWarning, match=rf"course.yaml: feature 0 \({feature['type']}\): {message}"):
    spec = parse_terrain({"features": [feature]}, source="course.yaml")
  assert len(spec.features) == 1  # still built: a warning, not an error


def test_plausible_specs_do_not_warn():
  with warnings.catch_warnings():
    warnings.simplefilter("error")
    spec = load_terrain(DEMO_COURSE)
    parse_terrain(terrain_to_dict(spec))
    parse_terrain({"features": [{**STAIRS, "treads": [0.3, 0.3, 0.05]}]})  # the last tread is the landing
