"""omnistair.dds imports numpy and cyclonedds only (the onboard loop adds omnistair.deploy): no torch, mjlab or
mujoco, so it runs on the robot's computer; the bridge (omnistair.sim.dds_bridge) is the only DDS module with
MuJoCo."""

import subprocess
import sys

import pytest

BLOCKED = ("torch", "mjlab", "mujoco", "warp", "rosbags")


@pytest.mark.parametrize("module", ["omnistair.dds.crc", "omnistair.dds.layout", "omnistair.dds.unitree_hg",
                                    "omnistair.dds.ros2_msgs", "omnistair.dds.remote", "omnistair.dds.transport",
                                    "omnistair.dds.command_writer", "omnistair.dds.onboard",
                                    "omnistair.dds.wire_topics", "omnistair.dds.inbox", "omnistair.dds.commander_check",
                                    "omnistair.dds.onboard_cfg", "omnistair.dds.onboard_summary"])
def test_dds_modules_import_without_torch_mjlab_mujoco(module):
  code = (
    "import sys\n"
    f"for name in {BLOCKED!r}:\n"
    "  sys.modules[name] = None  # any import of these now raises ImportError\n"
    f"import {module}\n"
    "print('ok')\n")
  r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
  assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-2000:]
