"""Real recordings' ordinary content never stops a replay: odometry before the first cloud, bad poses, an offset
lidar clock, clouds that find no pose, malformed messages, topics of the wrong type, all-NaN clouds."""

import weakref

import numpy as np
import pytest
from synthetic_bags import BASE, CLOUD, IDENTITY, ODOM, write_bag

from omnistair.cli.main import main
from omnistair.io.ros2 import BagEvent, BagWriter, pose_to_odometry, xyz_to_pointcloud2
from omnistair.perception.local_map import LocalMap
from omnistair.perception.recon_onnx import (SHIPPED_INT8_MODEL, SHIPPED_LIGHT_MODEL, SHIPPED_MODEL, ReconRunner)
from omnistair.perception.rolling_map import RollingMap
from omnistair.replay import ReplayCfg, replay
from contract_checks import one_error_line, strict_json


def run_json(args, capsys) -> tuple[int, dict | None, str]:
  rc = main(["replay", *args, "--json"])
  out, err = capsys.readouterr()
  return rc, (strict_json(out) if rc == 0 else None), err


SHIPPED = [p for p in (SHIPPED_MODEL, SHIPPED_INT8_MODEL, SHIPPED_LIGHT_MODEL) if p.exists()]


@pytest.mark.parametrize("model", SHIPPED, ids=[p.name for p in SHIPPED])
def test_the_map_before_the_first_cloud_carries_every_input_of_each_shipped_model(model):
  runner = ReconRunner(model, num_threads=1)
  for lm in (LocalMap.empty(0.0, status="no_pose"), RollingMap().extract(*_standing_frame())):
    assert set(runner.cell_inputs) <= set(lm.info)
    assert all(np.all(lm.info[n] == 0) for n in runner.cell_inputs)
    rec, _ = runner.reconstruct(lm)
    assert rec.height.shape == lm.height.shape and np.isfinite(rec.height).all()


def _standing_frame():
  from omnistair.perception.frames import FootFrame

  return FootFrame.from_base(BASE, IDENTITY), 0.0, BASE


def test_replay_with_odometry_before_the_first_cloud_and_the_shipped_model(tmp_path, capsys):
  assert SHIPPED_MODEL.exists()
  bag = write_bag(tmp_path / "bag", seconds=1.0, cloud_start=0.3)  # 15 odometry messages before the first cloud
  rc, doc, err = run_json(["--bag", str(bag)], capsys)
  assert rc == 0, err
  assert doc["frames"] == 50 and doc["clouds"] == 7 and doc["clouds_fused"] == 7 and "recon_ms_median" in doc
  assert doc["coverage_mean"] > 0.3


def test_nan_and_zero_quaternion_odometry_poses_are_dropped_and_counted(tmp_path, capsys):
  bad = {3: (np.array([np.nan, 0, 0.78]), IDENTITY), 5: (BASE, np.zeros(4)), 8: (BASE, np.array([np.inf, 0, 0, 0])),
         20: (BASE, np.array([1e-9, 0, 0, 0]))}
  bag = write_bag(tmp_path / "bag", odom_poses=lambda k, t: bad.get(k, (BASE, 2.0 * IDENTITY)))  # unnormalized: kept
  rc, doc, err = run_json(["--bag", str(bag)], capsys)
  assert rc == 0, err
  assert doc["odometry"] == 50 and doc["bad_poses"] == 4 and doc["frames"] == 46
  assert doc["clouds_fused"] == doc["clouds"] == 7


def test_an_offset_cloud_clock_is_said_in_one_line_with_both_ranges_and_can_be_shifted(tmp_path, capsys):
  bag = write_bag(tmp_path / "bag", cloud_offset=100.0)
  rc, doc, err = run_json(["--bag", str(bag)], capsys)
  assert rc == 0
  assert doc["clouds_fused"] == 0 and doc["clouds_without_pose"] == doc["clouds"] == 7
  assert doc["clock"] == {"clouds": [pytest.approx(100.3), pytest.approx(100.9)],
                          "odometry": [0.0, pytest.approx(0.98)]}
  lines = [x for x in err.splitlines() if "no cloud found" in x]
  assert len(lines) == 1 and lines[0].startswith("omnistair replay: warning: ")
  assert "[100.300, 100.900] s" in lines[0] and "[0.000, 0.980] s" in lines[0] and "--cloud-time-offset" in lines[0]
  rc, doc, err = run_json(["--bag", str(bag), "--cloud-time-offset", "-100", "--no-reconstruct"], capsys)
  assert rc == 0 and doc["clouds_fused"] == 7 and "no cloud found" not in err


def test_clouds_ahead_of_the_odometry_never_pile_up():
  cfg = ReplayCfg(max_pending_clouds=5)
  alive: list = []
  most = [0]
  pts = np.zeros((20_000, 3), np.float32)

  def events():
    for k in range(200):
      if k % 5 == 0:
        yield BagEvent("odom", 0.02 * k, pos=BASE, quat=IDENTITY, frame_id="odom")
      ev = BagEvent("cloud", 1000.0 + 0.1 * k, points=pts.copy(), frame_id="mid360")
      alive.append(weakref.ref(ev))
      yield ev
      del ev  # what is still alive now, the replay holds
      most[0] = max(most[0], sum(r() is not None for r in alive))

  run = replay(events(), cfg)
  for _ in run:
    pass
  stats = run.stats
  assert most[0] <= cfg.max_pending_clouds + 1  # the queue and the replay loop's last event
  assert stats.clouds == 200 and stats.clouds_without_pose == 200 and stats.clouds_queue_full == 195


def test_malformed_messages_are_counted_and_skipped_one_by_one(tmp_path, capsys):
  good = write_bag(tmp_path / "src")  # the reference run
  rng = np.random.default_rng(0)
  path = tmp_path / "bag"
  from synthetic_bags import floor_points_sensor

  pts = floor_points_sensor()
  with BagWriter(path, {CLOUD: "sensor_msgs/msg/PointCloud2", ODOM: "nav_msgs/msg/Odometry"}) as b:
    for k in range(50):
      t = 0.02 * k
      b.write(ODOM, pose_to_odometry(t, BASE, IDENTITY) if k != 10 else b"\x00\x01\x00\x00" + rng.bytes(40), t)
      if k >= 15 and k % 5 == 0:
        ok = k not in (25, 35)
        b.write(CLOUD, xyz_to_pointcloud2(pts, t, "mid360") if ok else b"\x00\x01\x00\x00" + rng.bytes(300), t)
  rc, doc, err = run_json(["--bag", str(path), "--no-reconstruct"], capsys)
  assert rc == 0, err
  assert doc["bad_messages"] == 3 and doc["odometry"] == 49 and doc["clouds"] == doc["clouds_fused"] == 5
  assert doc["bad_message"].startswith(CLOUD)
  rc, ref, _ = run_json(["--bag", str(good), "--no-reconstruct"], capsys)
  assert ref["bad_messages"] == 0 and "bad_message" not in ref


def test_a_topic_of_the_wrong_type_is_one_line_listing_the_bags_topics(tmp_path, capsys):
  path = tmp_path / "bag"
  with BagWriter(path, {CLOUD: "sensor_msgs/msg/LaserScan", ODOM: "nav_msgs/msg/Odometry",
                        "/imu": "sensor_msgs/msg/Imu"}) as b:
    b.write(ODOM, pose_to_odometry(0.0, BASE, IDENTITY), 0.0)
  assert main(["replay", "--bag", str(path), "--json"]) == 2
  out, err = capsys.readouterr()
  assert out == ""
  one_error_line(err, "replay", f"topic '{CLOUD}' is sensor_msgs/msg/LaserScan, not a cloud type",
                 "sensor_msgs/msg/PointCloud2 or livox_ros_driver2/msg/CustomMsg",
                 f"{ODOM} (nav_msgs/msg/Odometry, 1)", "/imu (sensor_msgs/msg/Imu, 0)")
  assert main(["replay", "--bag", str(path), "--cloud-topic", ODOM, "--odom-topic", "/imu"]) == 2
  one_error_line(capsys.readouterr().err, "replay", f"topic '{ODOM}' is nav_msgs/msg/Odometry, not a cloud type")
  assert main(["replay", "--bag", str(path), "--odom-topic", "/tf"]) == 2
  one_error_line(capsys.readouterr().err, "replay", "no topic '/tf'", f"{CLOUD} (sensor_msgs/msg/LaserScan, 0)")


def test_the_rolling_maps_own_counters_are_in_the_json(tmp_path, capsys):
  nan = np.full((1000, 3), np.nan, np.float32)
  far = np.tile(np.array([[100.0, 0.0, 0.0]], np.float32), (300, 1))
  bag = write_bag(tmp_path / "bag", cloud_points=lambda k: nan if k < 3 else far)
  rc, doc, err = run_json(["--bag", str(bag), "--no-reconstruct"], capsys)
  assert rc == 0, err
  assert doc["bad_messages"] == 0 and doc["clouds_fused"] == 7
  m = doc["map"]
  assert m["dropped_nonfinite"] == 3000 and m["dropped_range"] == 4 * 300 and m["points_fused"] == 0
  assert m["fused_frames"] == 7 and m["stale_frames"] == 0 and m["resets"] == 0 and m["extractions"] == 50
  assert {"dropped_outside", "stale_frames", "resets"} <= set(m)


def test_stale_clouds_and_an_odometry_jump_show_in_the_map_counters(tmp_path, capsys):
  jump = np.array([5.0, 0.0, 0.78])
  bag = write_bag(tmp_path / "bag", odom_poses=lambda k, t: (BASE if t < 0.55 else jump, IDENTITY))
  rc, doc, _ = run_json(["--bag", str(bag), "--no-reconstruct"], capsys)
  assert rc == 0 and doc["map"]["resets"] == 1
  path = tmp_path / "stale"
  from synthetic_bags import floor_points_sensor

  with BagWriter(path, {CLOUD: "sensor_msgs/msg/PointCloud2", ODOM: "nav_msgs/msg/Odometry"}) as b:
    for k in range(30):
      b.write(ODOM, pose_to_odometry(0.02 * k, BASE, IDENTITY), 0.02 * k)
    for t in (0.3, 0.4, 0.35, 0.4):  # two clouds stamped at or before the last one fused
      b.write(CLOUD, xyz_to_pointcloud2(floor_points_sensor(), t, "mid360"), 0.5)
  rc, doc, _ = run_json(["--bag", str(path), "--no-reconstruct"], capsys)
  assert rc == 0 and doc["clouds_fused"] == 4 and doc["map"]["stale_frames"] == 2 and doc["map"]["fused_frames"] == 2


def test_replay_out_writes_the_maps_and_the_figures_its_help_names(tmp_path, capsys):
  from PIL import Image

  bag = write_bag(tmp_path / "bag")
  rc, doc, err = run_json(["--bag", str(bag), "--out", str(tmp_path / "out")], capsys)
  assert rc == 0, err
  for name in ("maps.npz", "maps.png", "timeline.png"):
    assert (tmp_path / "out" / name).stat().st_size > 0
  with Image.open(tmp_path / "out" / "maps.png") as im:
    assert im.text["omnistair:model"] == "egau.onnx" and "cores" in im.text["omnistair:machine"]
  maps = np.load(tmp_path / "out" / "maps.npz")
  assert maps["raw"].shape == (50, 28, 20) and maps["recon"].shape == (50, 28, 20)
  assert main(["replay", "--help"]) == 0
  help_text = " ".join(capsys.readouterr().out.split())
  assert "maps.png" in help_text and "timeline.png" in help_text
