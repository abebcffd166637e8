"""`omnistair play`: a recorded bag on loopback DDS, received by a subscriber with the recorded stamps and bytes;
the re-encoding of what is not published as recorded (ROS 1 messages, poses that are not Odometry) and --restamp."""

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from omnistair.cli.play import ros2_sample, shift_stamps
from omnistair.dds import ros2_msgs as rm
from omnistair.dds.transport import DdsCfg, Node, matched_writers, take_raw
from omnistair.io import livox
from omnistair.io.bag import open_storage
from omnistair.io.ros2 import BagWriter, pose_to_odometry, typestore, xyz_to_pointcloud2
from omnistair.io.topics import CLOUD_TOPIC, ODOM_TOPIC

CLI = [sys.executable, "-m", "omnistair.cli.main"]
ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
  out = tmp_path_factory.mktemp("rec") / "bag"
  p = subprocess.run([*CLI, "record", "--out", str(out), "--seconds", "3"], capture_output=True, text=True, env=ENV,
                     timeout=300)
  assert p.returncode == 0, p.stderr[-2000:]
  return out


def bag_samples(path, topic):
  with open_storage(path) as bag:
    return [bytes(raw) for _, _, raw in bag.messages([topic])]


def test_play_on_loopback_delivers_the_recorded_samples(recorded, domain_id, tmp_path):
  node = Node(DdsCfg(domain_id, "lo"))
  r_cloud = node.reader(rm.ros_topic(CLOUD_TOPIC), rm.PointCloud2_, depth=1000, wait=False, reliable=True)
  r_odom = node.reader(rm.ros_topic(ODOM_TOPIC), rm.Odometry_, depth=1000, wait=False, reliable=True)
  out, err = tmp_path / "play.out", tmp_path / "play.err"
  p = subprocess.Popen([*CLI, "play", "--bag", str(recorded), "--domain-id", str(domain_id), "--rate", "2",
                        "--wait", "20", "--json"], stdout=open(out, "w"), stderr=open(err, "w"), env=ENV)
  got = {"cloud": [], "odom": []}
  try:
    seen_writer = False
    t_end = time.time() + 120
    while time.time() < t_end:
      seen_writer |= matched_writers(r_cloud) > 0
      got["cloud"] += [d for d, _ in take_raw(r_cloud, 256)]
      got["odom"] += [d for d, _ in take_raw(r_odom, 256)]
      if p.poll() is not None:
        break
      time.sleep(0.01)
    time.sleep(0.2)
    got["cloud"] += [d for d, _ in take_raw(r_cloud, 256)]
    got["odom"] += [d for d, _ in take_raw(r_odom, 256)]
    rc = p.wait(30)
  finally:
    if p.poll() is None:
      p.kill()
      p.wait(10)
    node.close()
  assert rc == 0, err.read_text()[-3000:]
  assert seen_writer
  doc = json.loads(out.read_text())
  clouds, odoms = bag_samples(recorded, CLOUD_TOPIC), bag_samples(recorded, ODOM_TOPIC)
  assert (len(clouds), len(odoms)) == (30, 150)
  t = doc["topics"]
  assert t[CLOUD_TOPIC]["published"] == 30 and t[ODOM_TOPIC]["published"] == 150
  assert t[CLOUD_TOPIC]["reencoded"] == 0 and t[ODOM_TOPIC]["reencoded"] == 0  # ROS 2 samples: as recorded
  assert t[CLOUD_TOPIC]["dds_type"] == "sensor_msgs::msg::dds_::PointCloud2_"
  assert t[CLOUD_TOPIC]["subscribers"] == 1 and t[ODOM_TOPIC]["subscribers"] == 1, doc
  assert not doc["restamped"]
  # every sample arrives, in order, with the recorded stamps and bytes (a DDS sample is padded to 4 bytes)
  assert (len(got["cloud"]), len(got["odom"])) == (30, 150), doc
  for sent, recv in ((clouds, got["cloud"]), (odoms, got["odom"])):
    for a, b in zip(sent, recv):
      assert b[:len(a)] == a and not any(b[len(a):])
  assert [rm.decode_pointcloud2(b).t for b in got["cloud"]] == [rm.decode_pointcloud2(a).t for a in clouds]
  stamps = [rm.decode_odometry(b).t for b in got["odom"]]
  assert stamps == [rm.decode_odometry(a).t for a in odoms]
  assert t[ODOM_TOPIC]["stamps"] == [stamps[0], stamps[-1]]
  np.testing.assert_array_equal(rm.decode_pointcloud2(got["cloud"][5]).points, rm.decode_pointcloud2(clouds[5]).points)
  # paced by the bag's clock at --rate 2: about half the bag's span
  assert doc["played_bag_s"] == pytest.approx(stamps[-1] - stamps[0], abs=0.03)
  assert 0.45 * doc["played_bag_s"] < doc["wall_s"] < 0.5 * doc["played_bag_s"] + 1.5, doc


def test_errors_are_one_line(recorded, capsys):
  from omnistair.cli.main import main

  assert main(["play", "--bag", str(recorded), "--odom-topic", "/nope"]) == 2
  err = capsys.readouterr().err.strip().splitlines()
  assert len(err) == 1 and "no topic '/nope'" in err[0] and "/dlio/odom_node/odom" in err[0]
  assert main(["play", "--bag", str(recorded), "--rate", "-1"]) == 2
  assert "--rate must be > 0" in capsys.readouterr().err
  assert main(["play", "--bag", str(recorded), "--domain-id", "999"]) == 2
  assert main(["play", "--bag", str(recorded.parent / "missing")]) == 2


def test_ros2_samples_pass_as_recorded_and_others_are_reencoded(tmp_path):
  raw = rm.encode_odometry(1.5, [1, 2, 3], [0.5, 0.5, 0.5, 0.5], "odom", "pelvis")
  assert ros2_sample(raw, "nav_msgs/msg/Odometry", "cdr") == (raw, False)
  # a PoseStamped becomes the Odometry of its pose
  ts = typestore().types
  g = "geometry_msgs/msg/"
  ps = ts[g + "PoseStamped"](header=ts["std_msgs/msg/Header"](stamp=ts["builtin_interfaces/msg/Time"](sec=3, nanosec=7),
                                                              frame_id="map"),
                             pose=ts[g + "Pose"](position=ts[g + "Point"](x=1.0, y=-2.0, z=0.5),
                                                 orientation=ts[g + "Quaternion"](x=0.0, y=0.0, z=0.6, w=0.8)))
  out, re = ros2_sample(typestore().serialize_cdr(ps, g + "PoseStamped"), g + "PoseStamped", "cdr")
  o = rm.decode_odometry(out)
  assert re and o.t == 3 + 7e-9 and o.frame_id == "map" and o.pos.tolist() == [1, -2, 0.5]
  assert o.quat.tolist() == [0.8, 0, 0, 0.6]
  # ROS 1 bag: PointCloud2, Odometry and CustomMsg rebuilt as the ROS 2 samples
  pts = np.random.default_rng(0).normal(size=(40, 3)).astype(np.float32)
  bag = tmp_path / "r1.bag"
  with BagWriter(bag, {"/c": "sensor_msgs/msg/PointCloud2", "/o": "nav_msgs/msg/Odometry", "/l": livox.MSGTYPE},
                 storage="ros1") as w:
    w.write("/c", xyz_to_pointcloud2(pts, 2.25, "mid360"), 2.25)
    w.write("/o", pose_to_odometry(2.5, np.array([1.0, 2.0, 0.8]), np.array([0.9, 0.1, 0.2, 0.3])), 2.5)
    w.write("/l", livox.encode_cdr(3.0, "livox_frame", pts, offset_time=np.arange(40) * 1000), 3.0)
  with open_storage(bag) as b:
    samples = {t: bytes(raw) for t, _, raw in b.messages(["/c", "/o", "/l"])}
  c, re = ros2_sample(samples["/c"], "sensor_msgs/msg/PointCloud2", "ros1")
  assert re and c == typestore().serialize_cdr(xyz_to_pointcloud2(pts, 2.25, "mid360"), "sensor_msgs/msg/PointCloud2")
  o, _ = ros2_sample(samples["/o"], "nav_msgs/msg/Odometry", "ros1")
  odom = pose_to_odometry(2.5, np.array([1.0, 2.0, 0.8]), np.array([0.9, 0.1, 0.2, 0.3]))
  assert o == typestore().serialize_cdr(odom, "nav_msgs/msg/Odometry")
  lv, _ = ros2_sample(samples["/l"], livox.MSGTYPE, "ros1")
  assert lv == livox.encode_cdr(3.0, "livox_frame", pts, offset_time=np.arange(40) * 1000)


def test_restamp_shifts_the_header_and_a_livox_timebase():
  raw = rm.encode_odometry(1.75, [1, 2, 3], [1, 0, 0, 0])
  shifted = shift_stamps(raw, 1_700_000_000 * 10**9 + 500_000_000)
  o = rm.decode_odometry(shifted)
  assert (o.t, shifted[12:]) == (1_700_000_002.25, raw[12:])
  pts = np.ones((5, 3), np.float32)
  lraw = livox.encode_cdr(2.0, "livox_frame", pts, offset_time=np.arange(5) * 1000, timebase=2_000_000_000 - 500)
  c = livox.decode_cdr(shift_stamps(lraw, 10 * 10**9 + 1, livox=True))
  assert c.t == pytest.approx(12.000000001) and c.timebase == 12_000_000_000 - 499
  np.testing.assert_allclose(c.point_dt, livox.decode_cdr(lraw).point_dt, atol=1e-9)  # point times kept
  back = shift_stamps(raw, -2 * 10**9)  # before the epoch: sec -1, nanosec 750000000
  assert rm.decode_odometry(back).t == -0.25
  with pytest.raises(ValueError, match="does not fit"):
    shift_stamps(raw, 1 << 62)
