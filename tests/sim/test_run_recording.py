"""The recording of a run: ticks and footholds, the map in the world, the .npz round trip, filled by a closed loop."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from omnistair.deploy.perception import PolicyMap
from omnistair.errors import InputFileError, UserError
from omnistair.grid import GRID
from omnistair.perception.frames import FootFrame
from omnistair.perception.local_map import LocalMap
from omnistair.sim.deploy_eval import flight
from omnistair.sim.run_recording import HAZARDS, RunRecorder, RunRecording, hazard_label, height_rgb

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "deploy"))  # the synthetic G1 policy
from g1_policy import write_policy  # noqa: E402


def _recording() -> RunRecording:
  rec = RunRecording(terrain=flight(0.1, 0.3, False), joint_names=("a", "b"), meta={"maps": "raw", "seed": 3})
  rec.add_tick(0.0, np.zeros(9), None, None, mode="damping")  # no map yet
  h = np.linspace(-0.1, 0.2, GRID.nx * GRID.ny, dtype=np.float32).reshape(GRID.shape)
  invalid = np.zeros(GRID.shape, bool)
  invalid[0, :3] = True
  pm = PolicyMap(h, 0.05, LocalMap(h, invalid))
  rec.add_tick(0.02, np.arange(9.0), pm, FootFrame(1.0, 2.0, 0.1, math.pi / 2),
               FootFrame(1.01, 2.0, 0.1, math.pi / 2), mode="policy")
  rec.add_foothold(0.02, "left", [1.0, 2.1, 0.0], 0.3, "edge")
  rec.add_foothold(0.04, 1, [1.1, 1.9, 0.1], 0.0, "edge+riser")
  return rec


def test_ticks_and_footholds_round_trip_through_one_npz(tmp_path):
  rec = _recording()
  path = rec.save(tmp_path / "sub" / "run")  # folder made, suffix added
  assert path == tmp_path / "sub" / "run.npz" and path.is_file()
  back = RunRecording.load(path)
  assert back.terrain == rec.terrain and back.joint_names == ("a", "b") and back.meta == {"maps": "raw", "seed": 3}
  assert back.mode == ["damping", "policy"] and back.t == [0.0, 0.02]
  for k, v in rec.arrays().items():
    np.testing.assert_array_equal(back.arrays()[k], v, err_msg=k)
  a = back.arrays()
  assert np.isnan(a["map_height"][0]).all() and np.isnan(a["map_frame"][0]).all()
  assert a["map_measured"][1, 0, :3].tolist() == [False] * 3 and a["map_measured"][1].sum() == 560 - 3
  assert [HAZARDS[c] for c in a["foothold_hazard"]] == ["edge", "edge+riser"] and a["foothold_foot"].tolist() == [0, 1]


def test_the_map_is_drawn_at_the_true_foot_frame():
  rec = _recording()
  assert rec.map_points(0) is None  # no map at that tick
  pts = rec.map_points(1)
  assert pts.shape == (560, 3)
  # cell (0, 0) is at (-0.675, -0.475) in F; F is at (1.01, 2.0, 0.1), heading +y
  np.testing.assert_allclose(pts[0], [1.01 + 0.475, 2.0 - 0.675, 0.1 + rec.map_height[1][0, 0]], atol=1e-6)
  pos, codes = rec.footholds_until(0.03)
  assert pos.shape == (1, 3) and codes.tolist() == [1]
  assert rec.tick_at(0.03) == 1 and rec.tick_at(-1.0) == 0 and rec.tick_at(0.02) == 1


def test_labels_and_colours():
  assert [hazard_label(e, r) for e, r in ((0, 0), (1, 0), (0, 1), (1, 1))] == list(HAZARDS)
  rgb = height_rgb(np.array([-1.0, 0.0, 1.0, np.nan]))
  assert rgb.dtype == np.uint8 and rgb[0, 2] > rgb[0, 0] and rgb[2, 0] > rgb[2, 2] and rgb[3].tolist() == [128] * 3


def test_bad_files_and_paths_are_the_users(tmp_path):
  with pytest.raises(InputFileError, match="no such run recording"):
    RunRecording.load(tmp_path / "missing.npz")
  (tmp_path / "junk.npz").write_bytes(b"not a zip")
  with pytest.raises(InputFileError, match="not a run recording"):
    RunRecording.load(tmp_path / "junk.npz")
  np.savez(tmp_path / "other.npz", x=np.zeros(3))
  with pytest.raises(InputFileError, match="not a run recording"):
    RunRecording.load(tmp_path / "other.npz")
  (tmp_path / "file").write_text("")
  with pytest.raises(UserError, match="cannot write the run recording") as e:
    _recording().save(tmp_path / "file" / "run.npz")  # a folder that is a file
  assert "\n" not in str(e.value)
  with pytest.raises(ValueError, match="hazard"):
    RunRecording().add_foothold(0.0, 0, [0, 0, 0], 0.0, "slippery")


def test_a_closed_loop_run_fills_the_recording(tmp_path):
  from omnistair.sim.closed_loop import ClosedLoopCfg, ClosedLoopSim

  terrain = flight(0.1, 0.3, False)
  sim = ClosedLoopSim(write_policy(tmp_path / "policy.onnx"), terrain, ClosedLoopCfg(seconds=1.6, maps="raw"))
  rec = RunRecording()
  run = sim.run(RunRecorder(rec))
  assert rec.t == [r.t for r in run.ticks] and rec.mode == [r.mode for r in run.ticks]
  assert rec.terrain is terrain and rec.joint_names == sim.robot.joint_names
  assert rec.qpos[-1].shape == (sim.model.nq,)
  with_map = [i for i, r in enumerate(run.ticks) if r.policy_map is not None]
  assert with_map and all(not np.isnan(rec.map_height[i]).any() for i in with_map)
  i = with_map[-1]
  np.testing.assert_array_equal(rec.map_height[i], run.ticks[i].policy_map.height)
  fr = run.ticks[i].frame
  assert rec.map_frame[i].tolist() == [fr.x, fr.y, fr.z, fr.yaw]
  pose = run.base_pose[i]  # the true pelvis pose of that tick
  assert rec.true_frame[i][[0, 1, 3]] == pytest.approx(pose[[0, 1, 3]])
  assert rec.map_points(i).shape == (560, 3)
  assert all(0 <= f[4] < len(HAZARDS) and f[1] in (0, 1) for f in rec.footholds)
  back = RunRecording.load(rec.save(tmp_path / "run.npz"))
  assert len(back) == len(rec) and back.terrain == terrain and len(back.footholds) == len(rec.footholds)
  assert back.scene_model().nq == sim.model.nq  # the scene to view it with has the physics model's qpos
