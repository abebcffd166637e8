"""`omnistair replay` and `omnistair demo` take the rolling map's cell statistic and terrain band as flags: bad values
are one line and exit 2, the JSON echoes what was used, and the band drops (and counts) structure overhead."""

import dataclasses

import numpy as np
import pytest
from contract_checks import one_error_line, strict_json
from small_course import SMALL_COURSE

from omnistair.cli import map_flags
from omnistair.cli.main import main
from omnistair.io.ros2 import BagWriter, pose_to_odometry, xyz_to_pointcloud2
from omnistair.perception.rolling_map import RollingMapCfg
from omnistair.replay import GuardrailTally

BASE = np.array([0.0, 0.0, 0.78])


def _bag(path):
  """1 s standing still at the origin (odometry 50 Hz); 8 clouds in the odometry frame: the floor around the
  robot and a ceiling 2.0 m above it, 1 m ahead (1.7 m above the band's 0.3 + 0.9 * 1 m there)."""
  rng = np.random.default_rng(0)
  floor = np.column_stack([rng.uniform(-0.8, 0.8, (2000, 2)), np.zeros(2000)])
  ceiling = np.column_stack([rng.uniform(0.9, 1.1, 300), rng.uniform(-0.1, 0.1, 300), np.full(300, 2.0)])
  pts = np.vstack([floor, ceiling]).astype(np.float32)
  topics = {"/cloud": "sensor_msgs/msg/PointCloud2", "/odom": "nav_msgs/msg/Odometry"}
  with BagWriter(path, topics) as bag:
    for k in range(50):
      t = 0.02 * k
      bag.write("/odom", pose_to_odometry(t, BASE, np.array([1.0, 0, 0, 0])), t)
      if k % 5 == 0 and k >= 10:
        bag.write("/cloud", xyz_to_pointcloud2(pts, t, "odom"), t)
  return path


def _replay(bag, capsys, *flags):
  rc = main(["replay", "--bag", str(bag), "--cloud-topic", "/cloud", "--odom-topic", "/odom", "--cloud-frame", "odom",
             "--no-reconstruct", "--json", *flags])
  out, err = capsys.readouterr()
  return rc, out, err


def test_flag_defaults_are_the_rolling_maps():
  cfg = RollingMapCfg()
  assert map_flags.DEFAULT_CELL_STATISTIC == cfg.cell_statistic
  assert map_flags.parse_max_rise(map_flags.DEFAULT_MAX_RISE) == cfg.max_rise
  assert map_flags.DEFAULT_MAX_RISE_SLOPE == cfg.max_rise_slope
  assert map_flags.MapFlags.parse("top", "0.3", 0.9).floating_step == cfg.floating_step
  assert map_flags.MapFlags.floating_step == cfg.floating_step
  from omnistair.perception.rolling_map import CELL_STATISTICS

  assert set(map_flags.CELL_STATISTIC_CHOICES) == set(CELL_STATISTICS)


def test_parsed_flags_set_the_map_config():
  f = map_flags.MapFlags.parse("median", "None", 0.5)
  assert f == map_flags.MapFlags("median", None, 0.5)
  cfg = f.apply(dataclasses.replace(RollingMapCfg(), merge_dz=0.05), base_height=0.7)
  assert (cfg.cell_statistic, cfg.max_rise, cfg.max_rise_slope, cfg.base_height, cfg.merge_dz) == \
    ("median", None, 0.5, 0.7, 0.05)
  assert map_flags.MapFlags.parse("top", "0.25", 0.0).max_rise == 0.25
  g = map_flags.MapFlags.parse("top", "0.3", 0.9, "none")
  assert g.floating_step is None and g.apply(RollingMapCfg()).floating_step is None
  assert map_flags.MapFlags.parse("top", "0.3", 0.9, "0.2").apply(RollingMapCfg()).floating_step == 0.2


@pytest.mark.parametrize("flags, named", [
  (("--cell-statistic", "mean"), "--cell-statistic"),
  (("--max-rise", "-0.1"), "--max-rise"),
  (("--max-rise", "high"), "--max-rise"),
  (("--max-rise", "inf"), "--max-rise"),
  (("--max-rise-slope", "-1"), "--max-rise-slope"),
  (("--max-rise-slope", "nan"), "--max-rise-slope"),
  (("--floating-step", "0"), "--floating-step"),
  (("--floating-step", "step"), "--floating-step"),
])
@pytest.mark.parametrize("command", ["replay", "demo"])
def test_a_bad_value_is_one_line_and_exit_2(tmp_path, capsys, command, flags, named):
  bag = _bag(tmp_path / "bag")
  args = (["replay", "--bag", str(bag), "--json"] if command == "replay" else
          ["demo", "--out", str(tmp_path / "out"), "--no-reconstruct"])
  rc = main([*args, *flags])
  out, err = capsys.readouterr()
  assert rc == 2 and out == ""
  one_error_line(err, command, named, flags[1])
  assert not (tmp_path / "out").exists()  # nothing ran


def test_replay_json_echoes_the_statistic_and_band_and_counts_the_overhead(tmp_path, capsys):
  bag = _bag(tmp_path / "bag")
  rc, out, err = _replay(bag, capsys)
  assert rc == 0, err
  doc = strict_json(out)
  assert doc["cell_statistic"] == "top" and doc["floating_step"] == 0.3
  assert doc["terrain_band"] == {"max_rise": 0.3, "max_rise_slope": 0.9, "base_height": 0.78}
  assert doc["clouds_fused"] == 8
  assert doc["map"]["dropped_overhead"] == 8 * 300  # every ceiling return, no floor return
  assert doc["guardrails"] == {}  # no reconstruction: nothing to sum
  rc, out, err = _replay(bag, capsys, "--cell-statistic", "max", "--max-rise", "none", "--max-rise-slope", "0.5",
                         "--nominal-base-height", "0.7", "--floating-step", "none")
  assert rc == 0, err
  doc = strict_json(out)
  assert doc["cell_statistic"] == "max" and doc["floating_step"] is None
  assert doc["terrain_band"] == {"max_rise": None, "max_rise_slope": 0.5, "base_height": 0.7}
  assert doc["map"]["dropped_overhead"] == 0
  rc, out, err = _replay(bag, capsys, "--max-rise", "1.8", "--max-rise-slope", "0", "--nominal-base-height", "0.5")
  doc = strict_json(out)  # soles at 0.78 - 0.5 = 0.28: the ceiling rises 1.72 above them, under the 1.8 band
  assert rc == 0 and doc["map"]["dropped_overhead"] == 0 and doc["terrain_band"]["base_height"] == 0.5
  rc, out, err = _replay(bag, capsys, "--max-rise", "1.8", "--max-rise-slope", "0")  # soles at 0: 2.0 m, over it
  assert rc == 0 and strict_json(out)["map"]["dropped_overhead"] == 8 * 300


def test_guardrail_reports_are_summed_over_frames():
  g = GuardrailTally()
  for report in ({"outliers": 2, "clamped": 5, "fallback": False}, None, {},
                 {"outliers": 1, "clamped": 0, "fallback": True}, {"outliers": 0, "clamped": 3, "fallback": True}):
    g.add(report)
  assert g.totals == {"outliers": 3, "clamped": 8, "fallback": 2} and g.frames == 3
  g.add({"fallback": np.bool_(True), "outliers": np.int64(4), "note": "text is not a count"})
  assert g.totals == {"outliers": 7, "clamped": 8, "fallback": 3}




@pytest.mark.slow
def test_demo_metrics_echo_the_statistic_and_band(tmp_path, capsys):
  spec = tmp_path / "two_steps.yaml"
  spec.write_text(SMALL_COURSE)
  rc = main(["demo", "--out", str(tmp_path / "out"), "--terrain-spec", str(spec), "--no-reconstruct",
             "--no-with-baseline", "--cell-statistic", "level", "--max-rise", "none", "--max-rise-slope", "0.7"])
  assert rc == 0, capsys.readouterr().err[-2000:]
  m = strict_json((tmp_path / "out" / "metrics.json").read_text())
  assert m["cell_statistic"] == "level"
  assert m["terrain_band"] == {"max_rise": None, "max_rise_slope": 0.7, "base_height": 0.78}
  assert m["map_stats"]["dropped_overhead"] == 0 and m["map_stats"]["points_fused"] > 0


def test_replay_json_sums_the_guardrail_reports_of_the_reconstructed_maps(tmp_path, capsys):
  from omnistair.perception.guardrails import REPORT_KEYS
  from omnistair.perception.recon_onnx import SHIPPED_MODEL

  if not SHIPPED_MODEL.exists():
    pytest.skip(f"the shipped model {SHIPPED_MODEL} is not installed")
  bag = _bag(tmp_path / "bag")
  rc = main(["replay", "--bag", str(bag), "--cloud-topic", "/cloud", "--odom-topic", "/odom", "--cloud-frame", "odom",
             "--json"])
  out, err = capsys.readouterr()
  assert rc == 0, err
  doc = strict_json(out)
  g = doc["guardrails"]
  assert set(g) == set(REPORT_KEYS) and all(isinstance(v, int) for v in g.values())
  assert g["enabled"] == doc["frames"] == 50  # a bool: the frames where it held
  # the maps before the first cloud (0.2 s of 50 Hz extraction) hold no measured cell: the raw-map fallback
  assert 10 <= g["fallback"] < doc["frames"] and g["measured"] > 0
