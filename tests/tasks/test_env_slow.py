"""mjlab-level checks: built envs, raster vs MuJoCo ray casts, smoke training, export, eval, bench (slow)."""

import json
import subprocess
import sys

import mujoco
import numpy as np
import onnxruntime as ort
import pytest
import torch

from omnistair.grid import GRID
from omnistair.perception.frames import FootFrame

pytestmark = pytest.mark.slow
TASK = "Omnistair-Stairs-Unitree-G1"


@pytest.fixture(scope="module")
def envs():
  from omnistair.tasks.tools import make_env

  train = make_env(TASK, 2, "cpu", seed=3)
  play = make_env(TASK, 2, "cpu", play=True, seed=3)
  yield train, play
  train.close()
  play.close()


def test_train_and_play_envs_have_equal_obs_and_action_dims(envs):
  train, play = envs
  assert train.observation_manager.group_obs_dim == play.observation_manager.group_obs_dim
  assert train.action_manager.total_action_dim == play.action_manager.total_action_dim == 29
  obs, _ = train.reset()
  assert tuple(obs["actor_map"].shape) == (2, 5, 28, 20) == tuple(obs["critic_map"].shape)
  assert obs["critic"].shape[1] == obs["actor"].shape[1] + 3


def test_raster_matches_mujoco_rays(envs):
  from omnistair.tasks.mdp import get_height_field

  env = envs[0]
  hf = get_height_field(env)
  m = env.sim.mj_model
  d = mujoco.MjData(m)
  mujoco.mj_forward(m, d)
  terrain_bodies = {b for b in range(m.nbody) if m.body(b).name.split("/")[-1] == "terrain"}
  rng = np.random.default_rng(0)
  gen = env.scene.terrain.cfg.terrain_generator
  hx, hy = gen.num_rows * gen.size[0] / 2, len(gen.sub_terrains) * gen.size[1] / 2
  geomid = np.zeros(1, np.int32)
  errs = []
  for _ in range(400):
    x, y = rng.uniform(-hx, hx), rng.uniform(-hy, hy)
    dist = mujoco.mj_ray(m, d, np.array([x, y, 5.0]), np.array([0.0, 0.0, -1.0]), None, 1, -1, geomid)
    if dist < 0 or int(m.geom_bodyid[geomid[0]]) not in terrain_bodies:
      continue
    errs.append(abs((5.0 - dist) - float(hf.sample(torch.tensor([[x, y]], dtype=torch.float32))[0])))
  errs = np.array(errs)
  assert len(errs) > 300
  # Exact except within one raster cell of a riser or on heightfield slopes (<= tan(0.4) * cell).
  assert np.median(errs) < 1e-3 and np.mean(errs < 0.01) > 0.97


def test_env_map_is_the_perception_grid_in_the_foot_frame(envs):
  from omnistair.tasks.mdp import base_yaw, get_height_field

  env = envs[1]
  obs, _ = env.reset()
  for _ in range(3):
    obs, *_ = env.step(torch.zeros(2, 29))
  robot = env.scene["robot"]
  hf = get_height_field(env)
  pos = robot.data.root_link_pos_w.numpy()
  yaw = base_yaw(robot.data.root_link_quat_w).numpy()
  feet = robot.data.site_pos_w[:, robot.find_sites(("left_foot", "right_foot"))[0], 2].numpy()
  for b in range(2):
    frame = FootFrame(pos[b, 0], pos[b, 1], float(feet[b].min()), float(yaw[b]))
    wxy = torch.tensor(frame.to_world_xy(GRID.centers_xy()), dtype=torch.float32)
    ref = (hf.sample(wxy) - frame.z).clamp(-1, 1).numpy()
    np.testing.assert_allclose(obs["critic_map"][b, -1].numpy(), ref, atol=1e-4)
  # The actor map is the same map with bounded noise and dropout.
  diff = (obs["actor_map"][:, -1] - obs["critic_map"][:, -1]).abs()
  dropped = obs["actor_map"][:, -1] == 0
  assert float(diff[~dropped].max()) <= 0.05 + 1e-5


def test_site_positions_without_site_quaternions(envs):
  from omnistair.tasks.mdp import FEET_SITES, sites_pos_w

  env = envs[0]
  env.step(torch.zeros(2, 29))
  robot = env.scene["robot"]
  feet = robot.find_sites(FEET_SITES)[0]
  assert torch.equal(sites_pos_w(robot, feet), robot.data.site_pos_w[:, feet])
  assert torch.equal(sites_pos_w(robot, slice(None)), robot.data.site_pos_w)


def test_smoke_train_export_eval(tmp_path):
  from omnistair.tasks.evaluation import evaluate
  from omnistair.tasks.tools import export, train

  s = train(TASK, num_envs=4, max_iterations=2, minutes=None, log_dir=str(tmp_path / "run"), device="cpu",
            num_steps_per_env=4)
  assert s["iterations"] == 2 and s["checkpoint"].endswith("model_1.pt")
  rows = (tmp_path / "run" / "terrain_levels.csv").read_text().splitlines()
  assert rows[0] == "iteration,mean_terrain_level,mean_episode_return,mean_episode_length" and len(rows) == 3
  assert [int(r.split(",")[0]) for r in rows[1:]] == [0, 1]
  # Resume continues the iteration count with the next iteration (a checkpoint's iteration is its last
  # finished one; a fresh one-iteration run would end at 0). tests/tasks/test_resume.py checks the rest.
  s2 = train(TASK, num_envs=4, max_iterations=1, minutes=None, log_dir=str(tmp_path / "run2"), device="cpu",
             num_steps_per_env=4, resume=s["checkpoint"], reward_weights={"joint_torques": -2e-5})
  assert s2["last_iteration"] == s["last_iteration"] + 1 == 2
  assert s2["reward_weight_overrides"] == {"joint_torques": -2e-5}
  with pytest.raises(KeyError, match="unknown reward term"):
    train(TASK, num_envs=4, max_iterations=1, minutes=None, log_dir=str(tmp_path / "run3"), device="cpu",
          reward_weights={"joint_torque": -1.0})
  e = export(s["checkpoint"], TASK, str(tmp_path / "policy.onnx"))
  sess = ort.InferenceSession(e["onnx"])
  assert [i.name for i in sess.get_inputs()] == ["obs", "actor_map"]
  meta = sess.get_modelmeta().custom_metadata_map
  for k in ("joint_names", "default_joint_pos", "action_scale", "joint_stiffness", "joint_damping",
            "observation_layout", "map_history", "map_grid"):
    assert k in meta
  assert meta["map_history"] == "5" and len(meta["joint_names"].split(",")) == 29
  act = sess.run(None, {"obs": np.zeros((1, 96), np.float32), "actor_map": np.zeros((1, 5, 28, 20), np.float32)})[0]
  assert act.shape == (1, 29) and np.isfinite(act).all()
  # training leaves the same deploy-ready ONNX beside its checkpoints (where mjlab's runner writes its own)
  assert s["onnx"] == str(tmp_path / "run" / "run.onnx") and "onnx_error" not in s
  trained = ort.InferenceSession(s["onnx"])
  assert trained.get_modelmeta().custom_metadata_map == meta
  x = {"obs": np.ones((1, 96), np.float32), "actor_map": np.ones((1, 5, 28, 20), np.float32)}
  assert np.array_equal(trained.run(None, x)[0], sess.run(None, x)[0])
  r = evaluate(TASK, s["checkpoint"], heights=(0.15,), tread=0.3, duration_s=0.6, repeats=1,
               out_dir=str(tmp_path / "eval"), device="cpu", plots=True, settle_s=0.2)
  assert set(r["safe_stepping"]) == {f"{d}_{k}" for d in ("forward", "backward", "lateral")
                                     for k in ("ascent", "descent")}
  assert (tmp_path / "eval" / "safe_stepping.png").exists() and len(r["velocity_tracking"]["vx"]) == 30


def test_cli_export_is_quiet_unless_verbose(tmp_path):
  from omnistair.tasks.tools import train

  s = train(TASK, num_envs=2, max_iterations=1, minutes=None, log_dir=str(tmp_path / "run"), device="cpu",
            num_steps_per_env=2)
  cmd = [sys.executable, "-m", "omnistair.cli.main", "loco", "export", "--checkpoint", s["checkpoint"], "--out",
         str(tmp_path / "p.onnx"), "--json"]
  r = subprocess.run(cmd, capture_output=True, text=True, check=True)
  assert r.stderr == "" and json.loads(r.stdout)["onnx"] == str(tmp_path / "p.onnx")
  r = subprocess.run(cmd + ["--verbose"], capture_output=True, text=True, check=True)
  assert "Warp" in r.stderr and len(r.stderr.splitlines()) > 50 and json.loads(r.stdout)["onnx"]


def test_cli_eval_zero_and_bench_json(tmp_path):
  cmd = [sys.executable, "-m", "omnistair.cli.main", "loco", "eval", "--policy", "zero", "--heights", "0.1",
         "--duration-s", "0.4", "--settle-s", "0.1", "--out-dir", str(tmp_path), "--no-plots", "--json"]
  out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.strip().splitlines()[-1]
  res = json.loads(out)
  assert res["policy"] == "zero" and res["safe_stepping"]["forward_ascent"][0]["height"] == pytest.approx(0.1)
  cmd = [sys.executable, "-m", "omnistair.cli.main", "bench", "loco", "--num-envs", "2", "--steps", "3",
         "--warmup", "1", "--json"]
  out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.strip().splitlines()[-1]
  res = json.loads(out)
  assert set(res) >= {"steps_per_s", "stock_steps_per_s", "step_time_ratio"}
  assert res["step_time_ratio"] == pytest.approx(res["stock_steps_per_s"] / res["steps_per_s"])
