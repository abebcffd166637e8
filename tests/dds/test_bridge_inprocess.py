"""The simulated G1 on DDS in this process for a moment: what it publishes, counts and summarizes."""

import threading
import time

import numpy as np
import pytest

from omnistair.dds import ros2_msgs as rm
from omnistair.dds.transport import DdsCfg, Node, take_raw
from omnistair.dds.unitree_hg import LowState_, decode_lowstate
from omnistair.dds.wire_topics import WireTopics
from omnistair.terrain.spec import TerrainSpec


def test_bridge_publishes_states_odometry_and_clouds(domain_id, stiff_policy):
  from omnistair.sim.dds_bridge import Bridge, BridgeCfg

  topics = WireTopics(lowstate="rt/bip_state", lowcmd="rt/bip_cmd", cloud="rt/bip_cloud", odom="rt/bip_odom")
  node = Node(DdsCfg(domain_id))
  r_state = node.reader(topics.lowstate, LowState_, depth=1000, wait=False)
  r_odom = node.reader(topics.odom, rm.Odometry_, depth=100, wait=False)
  r_cloud = node.reader(topics.cloud, rm.PointCloud2_, depth=10, wait=False, reliable=True)
  b = Bridge(stiff_policy, TerrainSpec((), name="flat"), DdsCfg(domain_id),
             BridgeCfg(seconds=0.4, topics=topics, start_xy=(1.0, 2.0)), node=node)
  time.sleep(0.5)  # discovery of our own readers
  res = b.run(threading.Event())
  time.sleep(0.2)
  assert res["steps"] == 200 and res["lowstate_published"] == 200 and res["simulated_s"] == 0.4
  assert res["dds"] == {"domain_id": domain_id, "interface": "lo", **topics.summary()}
  assert res["lowcmd_applied"] == 0 and res["lowcmd_gap_ms"] is None and res["gantry_released_s"] is None
  assert res["lidar"]["clouds"] >= 1 and res["error"] is None
  assert res["base_xy"] == pytest.approx([1.0, 2.0], abs=0.01)  # held by the gantry
  states = [decode_lowstate(raw) for raw, _ in take_raw(r_state, 1000)]
  assert states and all(s.crc_ok and s.mode_machine == 5 for s in states)
  assert np.allclose(states[-1].quaternion, [1, 0, 0, 0], atol=1e-2) and states[-1].tick == 400
  assert len(take_raw(r_odom, 100)) >= 30  # 100 Hz
  assert len(take_raw(r_cloud, 10)) == res["clouds_published"] >= 1
