"""DDS on loopback in one process: raw samples against cyclonedds' own write/take, the second-publisher
check, the receive thread's drops and counters, the 500 Hz writer's command samples."""

import time

import numpy as np
import pytest

from omnistair.dds import ros2_msgs as rm
from omnistair.dds.command_writer import CommandWriter, period_stats
from omnistair.dds.commander_check import AnotherCommander, check_no_other_commander
from omnistair.dds.inbox import Inbox
from omnistair.dds.remote import encode_remote
from omnistair.dds.transport import DdsCfg, DdsError, Node, config_xml, matched_writers, take_raw, write_raw
from omnistair.dds.unitree_hg import LowCmd_, LowState_, MotorCmd_, decode_lowcmd, encode_lowstate
from omnistair.dds.wire_topics import WireTopics
from omnistair.deploy.messages import JointCommand
from omnistair.deploy.motors import G1_JOINTS


@pytest.fixture(scope="module")
def nodes(domain_id):
  return Node(DdsCfg(domain_id)), Node(DdsCfg(domain_id))


def wait_matched(reader, n=1, timeout=3.0):
  t0 = time.time()
  while matched_writers(reader) < n and time.time() - t0 < timeout:
    time.sleep(0.01)
  return matched_writers(reader)


def wait_samples(reader, timeout=2.0):
  t0 = time.time()
  while time.time() - t0 < timeout:
    got = take_raw(reader)
    if got:
      return got
    time.sleep(0.005)
  return []


def test_config_binds_loopback_with_unicast_discovery():
  xml = config_xml("lo")
  assert '<NetworkInterface name="lo"/>' in xml and "<AllowMulticast>false</AllowMulticast>" in xml
  assert '<Peer address="127.0.0.1"/>' in xml
  assert "AllowMulticast" not in config_xml("eth0") and 'name="eth0"' in config_xml("eth0")
  with pytest.raises(DdsError):
    config_xml("lo\"/><x")
  with pytest.raises(DdsError, match="domain id"):
    Node(DdsCfg(500))


def test_raw_samples_equal_cyclonedds_write_and_take(nodes):
  a, b = nodes
  r = b.reader("rt/test_raw", LowCmd_, depth=8)
  w = a.writer("rt/test_raw", LowCmd_)
  assert wait_matched(r) == 1
  m = LowCmd_(mode_machine=3, motor_cmd=[MotorCmd_(1, 0.5, 0, 0, 20.0, 1.0, 0)] * 35)
  w.write(m)  # cyclonedds' own path
  (raw, ts), = wait_samples(r)
  assert LowCmd_.deserialize(raw) == m and abs(ts * 1e-9 - time.time()) < 5.0
  write_raw(w, m.serialize())  # ours
  (raw2, _), = wait_samples(r)
  assert raw2 == raw
  w.write(m)
  assert r.take()[0] == m  # and cyclonedds reads what it wrote, as before


def test_second_lowcmd_publisher_is_refused(nodes):
  a, b = nodes
  mon = check_no_other_commander(b, "rt/lowcmd_refusal", discovery_s=0.2)  # nobody there: returns its reader
  w = a.writer("rt/lowcmd_refusal", LowCmd_)
  assert wait_matched(mon) == 1
  with pytest.raises(AnotherCommander, match="1 other publisher"):
    check_no_other_commander(b, "rt/lowcmd_refusal", discovery_s=0.2, reader=mon)
  del w


def test_inbox_decodes_drops_and_counts(nodes):
  a, b = nodes
  topics = WireTopics(lowstate="rt/ib_state", cloud="rt/ib_cloud", odom="rt/ib_odom")
  sent = []
  writer = CommandWriter(None, np.arange(29), send=sent.append)
  inbox = Inbox(b, topics, writer, max_cloud_points=1000)
  ws, wo, wc = (a.writer(topics.lowstate, LowState_), a.writer(topics.odom, rm.Odometry_),
                a.writer(topics.cloud, rm.PointCloud2_))
  for r in (inbox.r_state, inbox.r_odom, inbox.r_cloud):
    assert wait_matched(r) == 1
  q = np.linspace(0, 1, 29)
  good = encode_lowstate(10, 7, [1, 0, 0, 0], [0.1, 0, 0], [0, 0, 9.8], [0, 0, 0], q, q,
                         wireless_remote=encode_remote(("start",)))
  bad = bytearray(good)
  bad[40] ^= 1
  write_raw(ws, bytes(bad))
  write_raw(wo, rm.encode_odometry(1.0, [1, 2, 3], [1, 0, 0, 0]))
  write_raw(wc, rm.encode_pointcloud2(1.0, np.zeros((1001, 3), np.float32)))  # too large
  time.sleep(0.2)
  inbox.poll()
  write_raw(ws, good)
  nan = np.ones((10, 3), np.float32)
  nan[[2, 5]] = np.nan
  write_raw(wc, rm.encode_pointcloud2(1.1, nan))
  time.sleep(0.2)
  inbox.poll()
  write_raw(wc, rm.encode_pointcloud2(1.2, np.full((4, 3), np.nan, np.float32)))
  no_z = rm.PointCloud2_(rm.Header_(rm.Time_(1, 0), "mid360"), 1, 2, [rm.PointField_("x", 0, 7, 1),
                         rm.PointField_("y", 4, 7, 1)], False, 8, 16, bytes(16), True)
  wc.write(no_z)  # valid CDR (Cyclone itself drops samples that are not), but no z field
  time.sleep(0.2)
  inbox.poll()
  s = inbox.stats
  assert (s["states"], s["states_bad_crc"], s["odometry"]) == (1, 1, 1)
  assert (s["clouds"], s["clouds_oversize"], s["cloud_points_nonfinite"], s["clouds_empty"],
          s["clouds_malformed"]) == (4, 1, 2 + 4, 1, 1)
  state, odom, clouds, edges, _ = inbox.drain()
  assert state[1].tick == 10 and edges == {"start"} and len(odom) == 1 and odom[0].pos.tolist() == [1, 2, 3]
  assert len(clouds) == 1 and clouds[0][1].shape == (8, 3) and np.isfinite(clouds[0][1]).all()
  assert writer._mode_machine == 7  # from the valid state only
  assert inbox.published_at(1.1) == pytest.approx(time.time(), abs=5.0)


def test_inbox_counts_every_cloud_of_a_burst(nodes):
  """Clouds that come out of DDS together (a reliable reader delivers in order: those behind a large cloud whose
  fragments are being resent wait and come out with it) are all taken and counted, the newest two kept, the
  others counted as backlog drops (a history of 2 in the reader dropped the oldest uncounted: an oversize cloud
  at the head of such a burst was never seen by the inbox)."""
  a, b = nodes
  topics = WireTopics(lowstate="rt/ibb_state", cloud="rt/ibb_cloud", odom="rt/ibb_odom")
  inbox = Inbox(b, topics, None, max_cloud_points=1000)
  wc = a.writer(topics.cloud, rm.PointCloud2_, depth=10)
  assert wait_matched(inbox.r_cloud) == 1
  write_raw(wc, rm.encode_pointcloud2(1.0, np.zeros((1001, 3), np.float32)))  # too large, first of the burst
  for k in range(1, 6):
    write_raw(wc, rm.encode_pointcloud2(1.0 + 0.1 * k, np.ones((10, 3), np.float32)))
  time.sleep(0.3)
  inbox.poll()
  s = inbox.stats
  assert (s["clouds"], s["clouds_oversize"], s["clouds_backlog_dropped"]) == (6, 1, 3), s
  _, _, clouds, _, _ = inbox.drain()
  assert [round(t, 3) for t, _ in clouds] == [1.4, 1.5]


def test_command_writer_holds_the_latest_command_in_motor_order():
  sent = []
  order = np.array([G1_JOINTS.index(n) for n in ("right_knee_joint", "left_knee_joint")])  # robot order: 9, 3
  w = CommandWriter(None, order, rate_hz=500, send=sent.append).start()
  try:
    time.sleep(0.05)
    assert sent == []  # no command, no mode_machine: nothing
    w.set(JointCommand(np.array([0.7, 0.3]), np.zeros(2), np.array([60.0, 50.0]), np.array([2.0, 1.0]), np.zeros(2)))
    time.sleep(0.05)
    assert sent == []  # still no mode_machine from the robot
    w.set_mode_machine(4)
    time.sleep(0.3)
    n = len(sent)
    assert n > 30  # ~150 at 500 Hz; a loaded machine delivers fewer
    assert len(set(sent)) == 1  # the same sample, held between commands
    f = decode_lowcmd(sent[-1])
    assert f.crc_ok and f.mode_machine == 4 and f.mode_pr == 0
    assert f.q[9] == np.float32(0.7) and f.q[3] == np.float32(0.3) and f.kp[9] == 60.0 and f.kd[3] == 1.0
    assert f.mode[[3, 9]].tolist() == [1, 1] and f.mode.sum() == 2  # other motors off
    w.set(JointCommand.damping(2, 3.0))
    time.sleep(0.05)
    f = decode_lowcmd(sent[-1])
    assert f.kp[9] == 0.0 and f.kd[9] == 3.0
    w.set(None)
    time.sleep(0.02)
    k = len(sent)
    time.sleep(0.1)
    assert len(sent) == k  # stopped
  finally:
    w.stop()
  st = w.stats()
  assert st["writes"] == len(sent) and st["period"]["n"] >= 1 and st["period"]["p50_ms"] > 0


def test_period_stats():
  s = period_stats(np.array([0.002] * 99 + [0.012]))
  assert s["p50_ms"] == pytest.approx(2.0) and s["max_ms"] == pytest.approx(12.0) and s["n"] == 100
  assert period_stats(np.zeros(0))["p99_ms"] is None


def test_wire_topics_default_to_the_ros2_names_on_dds():
  t = WireTopics()
  assert (t.lowstate, t.lowcmd, t.cloud, t.odom) == ("rt/lowstate", "rt/lowcmd", "rt/livox/lidar",
                                                     "rt/dlio/odom_node/odom")
  assert t.cloud_idl is rm.PointCloud2_ and WireTopics(cloud_type="livox").cloud_idl is rm.CustomMsg_
  assert t.summary() == {"lowstate": "rt/lowstate", "lowcmd": "rt/lowcmd", "cloud": "rt/livox/lidar",
                         "cloud_type": "pointcloud2", "odom": "rt/dlio/odom_node/odom"}
  with pytest.raises(ValueError, match="cloud type must be one of"):
    WireTopics(cloud_type="xyz")
