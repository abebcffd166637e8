"""The sensor extrinsic from a YAML file or flags, and a warning when clouds come in another frame."""

import json
import subprocess
import sys

import numpy as np
import pytest
from synthetic_bags import BASE, CLOUD, IDENTITY, ODOM

from omnistair.cli.main import main
from omnistair.io.extrinsic import G1_BODIES_IN_PELVIS, G1_MID360_JOINT, g1_mid360, load_extrinsic, make_extrinsic
from omnistair.io.ros2 import BagWriter, pose_to_odometry, xyz_to_pointcloud2
from omnistair.sim.scene import Mid360Mount

UPRIGHT = {"parent": "torso_link", "xyz": [0.0002835, 0.00003, 0.41618], "rpy": [0.0, 0.04014, 0.0]}
"""The other mid360_joint of Unitree's G1 URDFs (see docs/recordings.md)."""


def _simulated_g1():
  """The simulated scene's G1 (mjlab's model with the mid360 site), pelvis at the origin, default pose."""
  from omnistair.sim.robot import KinematicG1
  from omnistair.sim.scene import build_scene
  from omnistair.terrain.spec import TerrainSpec

  robot = KinematicG1(build_scene(TerrainSpec()))
  robot.set_state(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))
  return robot


def test_the_default_mount_constant_is_the_simulated_scene_s():
  m = Mid360Mount()
  assert (G1_MID360_JOINT.parent, G1_MID360_JOINT.xyz, G1_MID360_JOINT.rpy) == (m.body, m.xyz, m.rpy)
  robot = _simulated_g1()
  p, r = robot.sensor_pose()
  ext = g1_mid360()
  np.testing.assert_allclose(ext.xyz, p, atol=1e-9)
  np.testing.assert_allclose(ext.rot, r, atol=1e-9)
  for body, xyz in G1_BODIES_IN_PELVIS.items():  # the waist and torso, joints at zero: shifted, not turned
    b = robot.model.body(body).id
    np.testing.assert_allclose(robot.data.xpos[b], xyz, atol=1e-12)
    np.testing.assert_allclose(robot.data.xmat[b].reshape(3, 3), np.eye(3), atol=1e-12)


def test_the_default_mount_needs_no_mujoco():
  """On the robot (``deploy run``) the default extrinsic comes without MuJoCo, mjlab or the simulation."""
  code = ("import sys\n"
          "for name in ('mujoco', 'mjlab', 'omnistair.sim', 'omnistair.replay', 'omnistair.terrain'):\n"
          "  sys.modules[name] = None  # any import of these now raises ImportError\n"
          "from omnistair.io.extrinsic import g1_mid360\n"
          "print(g1_mid360().xyz.round(6).tolist())\n")
  r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
  assert r.returncode == 0 and r.stdout.strip() == "[-0.00368, 3e-05, 0.472434]", r.stderr[-2000:]


def test_the_default_mount_by_hand():
  # torso_link sits at (-0.0039635, 0, 0.044) in the pelvis; the joint adds (0.0002835, 0.00003, 0.428434)
  ext = g1_mid360()
  np.testing.assert_allclose(ext.xyz, [-0.00368, 0.00003, 0.472434], atol=1e-12)
  c, s = np.cos(0.0511), np.sin(0.0511)  # roll pi, then pitch 0.0511: Ry(0.0511) @ Rx(pi)
  np.testing.assert_allclose(ext.rot, [[c, 0.0, -s], [0.0, -1.0, 0.0], [-s, 0.0, -c]], atol=1e-12)
  assert ext.frame_ids == ("mid360", "livox_frame", "mid360_link")


def test_the_urdf_origin_on_torso_link_gives_omnistair_s_default():
  m = Mid360Mount()
  ext = make_extrinsic(m.xyz, m.rpy, parent="torso_link")
  p, r = g1_mid360().as_tuple()
  np.testing.assert_allclose(ext.xyz, p, atol=1e-9)
  np.testing.assert_allclose(ext.rot, r, atol=1e-9)


def test_a_yaml_extrinsic_reads_rpy_or_a_quaternion(tmp_path):
  f = tmp_path / "ext.yaml"
  f.write_text("xyz: [0.1, 0.0, 0.5]\nquat_wxyz: [0.0, 1.0, 0.0, 0.0]\nframe_id: livox_frame\n")
  ext = load_extrinsic(f)
  np.testing.assert_allclose(ext.rot, np.diag([1.0, -1.0, -1.0]), atol=1e-12)  # 180 degrees about x
  assert ext.frame_ids == ("livox_frame",) and ext.xyz.tolist() == [0.1, 0.0, 0.5]
  f.write_text("xyz: [0, 0, 0]\nrpy: [3.141592653589793, 0, 0]\n")
  np.testing.assert_allclose(load_extrinsic(f).rot, np.diag([1.0, -1.0, -1.0]), atol=1e-12)


def _bag_seen_from(path, xyz_b, rot_b, frame="livox_frame"):
  """Clouds of the floor seen by a sensor at (xyz_b, rot_b) on the pelvis; the robot stands at BASE."""
  xy = np.random.default_rng(0).uniform(-1.4, 1.4, (3000, 2))
  world = np.column_stack([xy, np.zeros(len(xy))])
  pts = ((world - (BASE + xyz_b)) @ rot_b).astype(np.float32)
  with BagWriter(path, {CLOUD: "sensor_msgs/msg/PointCloud2", ODOM: "nav_msgs/msg/Odometry"}) as b:
    for k in range(50):
      t = 0.02 * k
      b.write(ODOM, pose_to_odometry(t, BASE, IDENTITY), t)
      if k >= 10 and k % 5 == 0:
        b.write(CLOUD, xyz_to_pointcloud2(pts, t, frame), t)
  return path


def _floor(tmp_path, args, capsys, name):
  out = tmp_path / name
  assert main(["replay", *args, "--no-reconstruct", "--out", str(out), "--json"]) == 0
  capsys.readouterr()
  m = np.load(out / "maps.npz")
  raw, inv = m["raw"][-1], m["invalid"][-1]
  return raw[~inv]


def test_a_cloud_from_the_other_mount_needs_its_extrinsic(tmp_path, capsys):
  other = make_extrinsic(UPRIGHT["xyz"], UPRIGHT["rpy"], parent="torso_link")
  bag = _bag_seen_from(tmp_path / "bag", other.xyz, other.rot)
  # omnistair's upside-down mount assumed: the floor, seen upside down, lands 2.5 m up, above the terrain band
  wrong = _floor(tmp_path, ["--bag", str(bag), "--max-rise", "none"], capsys, "wrong")
  assert wrong.size > 300 and np.median(wrong) > 2.0
  assert _floor(tmp_path, ["--bag", str(bag)], capsys, "wrong_band").size < 0.1 * wrong.size
  f = tmp_path / "upright.yaml"
  f.write_text(json.dumps(UPRIGHT | {"frame_id": "livox_frame"}))  # JSON is YAML
  right = _floor(tmp_path, ["--bag", str(bag), "--extrinsic", str(f)], capsys, "right")
  assert right.size > 300 and abs(np.median(right)) < 0.01
  flags = ["--sensor-xyz", *map(str, other.xyz), "--sensor-rpy", *map(str, _rpy(other.rot))]
  by_flags = _floor(tmp_path, ["--bag", str(bag), *flags], capsys, "flags")
  np.testing.assert_allclose(np.sort(by_flags), np.sort(right), atol=1e-5)


def _rpy(r):
  """URDF roll, pitch, yaw of a rotation matrix (no gimbal lock here)."""
  return (float(np.arctan2(r[2, 1], r[2, 2])), float(-np.arcsin(r[2, 0])), float(np.arctan2(r[1, 0], r[0, 0])))


def test_clouds_in_another_frame_are_warned_about_once(tmp_path, capsys):
  p, r = g1_mid360().as_tuple()
  bag = _bag_seen_from(tmp_path / "velo", p, r, frame="velodyne")
  assert main(["replay", "--bag", str(bag), "--no-reconstruct", "--json"]) == 0
  err = capsys.readouterr().err
  lines = [x for x in err.splitlines() if "warning" in x]
  assert len(lines) == 1 and lines[0].startswith("omnistair replay: warning: clouds are in frame 'velodyne'")
  assert "--extrinsic" in lines[0]
  bag = _bag_seen_from(tmp_path / "odom", p, r, frame="odom")
  assert main(["replay", "--bag", str(bag), "--no-reconstruct", "--json"]) == 0
  assert "--cloud-frame odom" in capsys.readouterr().err
  bag = _bag_seen_from(tmp_path / "ok", p, r, frame="livox_frame")
  assert main(["replay", "--bag", str(bag), "--no-reconstruct", "--json"]) == 0
  assert "warning" not in capsys.readouterr().err


@pytest.mark.parametrize("text,message", [
  ("xyz: [0, 0]\n", "xyz must be 3 finite numbers"),
  ("rpy: [0, 0, 0]\n", "needs at least 'xyz'"),
  ("xyz: [0, 0, 0]\nyaw: 1\n", "unknown keys ['yaw']"),
  ("xyz: [0, 0, 0]\nparent: head\n", "parent 'head' is neither 'pelvis' nor a body of the G1"),
  ("xyz: [0, 0, 0]\nquat_wxyz: [0, 0, 0, 0]\n", "quat_wxyz has zero norm"),
  ("xyz: [0, 0, 0\n", "malformed YAML"),
])
def test_an_unusable_extrinsic_file_is_one_line(tmp_path, capsys, text, message):
  f = tmp_path / "ext.yaml"
  f.write_text(text)
  assert main(["replay", "--bag", str(tmp_path / "nope"), "--extrinsic", str(f)]) == 2
  err = capsys.readouterr().err
  assert err.startswith("omnistair replay: error: ") and err.count("\n") == 1 and str(f) in err and message in err
