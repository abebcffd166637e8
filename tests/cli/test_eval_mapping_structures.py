"""`omnistair eval mapping` on specs with structures and see-through treads: routes, floor and tread figures."""

import math

import numpy as np
import pytest

from contract_checks import strict_json
from omnistair.cli.main import main
from omnistair.grid import GRID
from omnistair.perception.frames import FootFrame
from omnistair.sim.courses import structure_routes
from omnistair.terrain.spec_file import parse_terrain

TINY = ("name: tiny_hall\nfeatures:\n  - type: slab\n    center: [0.0, 0.0]\n    size: [1.5, 2.0]\n"
        "    bottom: 2.5\n")


def test_structure_routes_walk_under_through_and_past():
  spec = parse_terrain({"features": [
    {"type": "slab", "center": [1.0, 0.0], "size": [20.0, 10.0], "bottom": 5.0},
    {"type": "door_frame", "center": [0.0, 2.0], "yaw": math.pi / 2, "width": 1.0, "height": 2.1},
    {"type": "table", "center": [0.0, -2.0], "size": [1.6, 0.8], "height": 0.75},
    {"type": "handrail", "start": [2.0, 0.0, 0.9], "end": [4.0, 0.0, 0.9]},
    {"type": "stairs", "origin": [0.0, 5.0], "width": 1.0, "treads": [0.3, 1.0], "risers": [0.17, 0.17],
     "start_height": 2.4, "overhead": True},
    {"type": "stairs", "origin": [9.0, 0.0], "width": 1.0, "treads": [0.3, 1.0], "risers": [0.17, 0.17]},
  ]})
  r = structure_routes(spec, speed=0.5)
  assert list(r) == ["structure0/slab", "structure1/door_frame", "structure2/table", "structure3/handrail",
                     "structure4/stairs"]  # the walkable flight is walked as stairs, not here

  def end(route):
    (seg,) = route.segments
    return (route.start_xy[0] + math.cos(route.start_yaw) * seg.vx * seg.duration,
            route.start_xy[1] + math.sin(route.start_yaw) * seg.vx * seg.duration)

  np.testing.assert_allclose(r["structure0/slab"].start_xy, (-2.0, 0.0))  # 6 m of the 20 m slab, centred
  np.testing.assert_allclose(end(r["structure0/slab"]), (4.0, 0.0), atol=1e-12)
  np.testing.assert_allclose(r["structure1/door_frame"].start_xy, (0.0, 0.0), atol=1e-12)  # 2 m before it
  np.testing.assert_allclose(r["structure2/table"].start_xy, (-1.8, -1.35))  # 0.25 m beside its long edge
  np.testing.assert_allclose(r["structure3/handrail"].start_xy, (1.5, 0.3))  # 0.3 m to its left
  np.testing.assert_allclose(r["structure4/stairs"].start_xy, (-1.0, 5.0))  # from 1 m before the flight
  np.testing.assert_allclose(end(r["structure4/stairs"]), (2.3, 5.0), atol=1e-12)
  assert r["structure0/slab"].segments[0].duration == pytest.approx(12.0)


def test_floor_and_tread_statistics_by_hand():
  from omnistair.cli.eval_mapping import FloorStats, TreadStats

  spec = parse_terrain({"features": [{"type": "stairs", "origin": [0.31, -1.0], "yaw": 0.0, "width": 4.0,
                                      "treads": [0.25, 1.0], "risers": [0.2, 0.2], "tread_kind": "grated"}]})
  frame = FootFrame(0.0, 0.0, 0.0, 0.0)
  world = frame.to_world_xy(GRID.centers_xy())
  gt = np.where(world[..., 0] > 0.56, 0.4, np.where(world[..., 0] > 0.31, 0.2, 0.0))  # what height_at gives
  floor = gt == 0.0  # cell centres at x < 0.31 (-0.675 .. 0.275): the first 20 of 28 rows
  h = gt.copy()
  h[0, :5] = 1.0  # five floor cells 1 m up: above 0.5 m
  h[1, :] += 0.02  # a floor row 2 cm up
  valid = np.ones(GRID.shape, bool)
  valid[2, :] = False
  on_parts = np.zeros(GRID.shape, bool)
  on_parts[0, :2] = True  # a post stands on two of the five (the map reads the post there)
  on_parts[2, 0] = True  # and on an invalid cell
  fs = FloorStats()
  fs.add(gt, gt, {"rolling_map": (h, valid)}, on_parts)
  r = fs.result()["rolling_map"]
  n = int((floor & valid).sum())
  assert n == 19 * 20 and r["floor_cells"] == n
  assert r["share_above_0_5m"] == pytest.approx(5 / n)
  assert r["clear_floor_cells"] == n - 2 and r["clear_share_above_0_5m"] == pytest.approx(3 / (n - 2))
  err = (h - gt)[floor & valid]
  assert r["floor_std"] == pytest.approx(err.std()) and r["floor_bias"] == pytest.approx(err.mean())
  ts = TreadStats(spec.stairs()[0])
  h2 = gt.copy()
  h2[26, :] -= 0.05
  ts.add(world, gt, {"rolling_map": (h2, valid)})
  t = ts.result()
  # tread 0 spans x 0.31-0.56: the cells centred at 0.375 .. 0.525 (rows 21-24) lie wholly on it; tread 1
  # from 0.56: rows 26 and 27 (row 25, centred at 0.575, straddles the riser); all 20 columns are inside
  # the 4 m flight
  assert [row["rolling_map"]["cells"] for row in t["treads"]] == [4 * 20, 2 * 20]
  assert t["treads"][0]["rolling_map"]["mean_error"] == pytest.approx(0.0)
  assert t["treads"][1]["rolling_map"]["mean_error"] == pytest.approx(-0.05 / 2)
  assert t["max_abs_mean_error"]["rolling_map"] == pytest.approx(0.05 / 2)
  assert [row["true_height"] for row in t["treads"]] == pytest.approx([0.2, 0.4])


def test_eval_mapping_of_a_tiny_structure_spec_prints_strict_json(tmp_path, capsys):
  spec = tmp_path / "tiny.yaml"
  spec.write_text(TINY)
  assert main(["eval", "mapping", "--terrain-spec", str(spec), "--json"]) == 0
  doc = strict_json(capsys.readouterr().out)
  assert doc["egau_model"] == "egau.onnx"  # structures: EGAU on by default
  (key,) = doc["floor"]["structure_routes"]
  assert key == "structure0/slab" and doc["routes"][key]["frames"] > 0
  slab = doc["floor"]["structure_routes"][key]
  for m in ("rolling_map", "baseline", "egau"):
    assert slab[m]["floor_cells"] > 0 and 0.0 <= slab[m]["share_above_0_5m"] <= 1.0
    assert slab[m]["floor_std"] >= 0.0
    assert slab[m]["clear_floor_cells"] == slab[m]["floor_cells"]  # a slab stands on nothing
  assert slab["egau"]["floor_cells"] == slab["frames"] * GRID.nx * GRID.ny  # EGAU fills every cell: all floor here
  assert doc["treads"] == {} and all(v == {"frames": 0} for v in doc["per_direction"].values())


def test_eval_mapping_of_a_spec_with_nothing_to_walk_is_an_error(tmp_path, capsys):
  from contract_checks import one_error_line

  spec = tmp_path / "boxes.yaml"
  spec.write_text("features:\n  - type: box\n    center: [1, 0]\n    size: [1, 1]\n    height: 0.1\n")
  assert main(["eval", "mapping", "--terrain-spec", str(spec)]) == 2
  one_error_line(capsys.readouterr().err, "eval mapping", str(spec), "has no stairs feature or structure")
