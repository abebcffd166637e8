"""A training stage's plumbing (scripts/offline): the compact checkpoint and the stage's record.json."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

REPO = Path(__file__).resolve().parent.parent
OFFLINE = REPO / "scripts" / "offline"
_spec = importlib.util.spec_from_file_location("compact_checkpoint", OFFLINE / "compact_checkpoint.py")
compact_checkpoint = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(compact_checkpoint)


def _checkpoint(path: Path, lr=3.7e-4):
  """An rsl_rl-style checkpoint of a small actor/critic after a few Adam steps."""
  torch.manual_seed(0)
  actor, critic = torch.nn.Linear(64, 32), torch.nn.Linear(64, 1)
  opt = torch.optim.Adam(list(actor.parameters()) + list(critic.parameters()), lr=lr)
  for _ in range(3):
    opt.zero_grad()
    x = torch.randn(16, 64)
    (actor(x).square().mean() + critic(x).mean() * 1e-3).backward()
    opt.step()
  ckpt = {"actor_state_dict": actor.state_dict(), "critic_state_dict": critic.state_dict(),
          "optimizer_state_dict": opt.state_dict(), "iter": 41,
          "infos": {"terrain_levels": torch.tensor([3, 1]), "env_state": {"common_step_counter": 984}}}
  torch.save(ckpt, path)
  return ckpt, actor, critic


def _fresh_adam():
  actor, critic = torch.nn.Linear(64, 32), torch.nn.Linear(64, 1)
  return torch.optim.Adam(list(actor.parameters()) + list(critic.parameters()), lr=1e-3)


def test_moments_in_bfloat16_load_back_as_float32_within_its_precision(tmp_path):
  ckpt, _, _ = _checkpoint(tmp_path / "model_41.pt")
  info = compact_checkpoint.compact(tmp_path / "model_41.pt", tmp_path / "model.pt")
  assert info["moments"] == "bfloat16" and info["iter"] == 41
  assert info["bytes"] == (tmp_path / "model.pt").stat().st_size < info["source_bytes"]
  small = torch.load(tmp_path / "model.pt", weights_only=False)
  for k in ("actor_state_dict", "critic_state_dict"):
    for name, t in ckpt[k].items():
      assert torch.equal(small[k][name], t)  # parameters exact
  assert small["iter"] == 41 and torch.equal(small["infos"]["terrain_levels"], torch.tensor([3, 1]))
  assert small["infos"]["env_state"] == {"common_step_counter": 984}
  opt = _fresh_adam()
  opt.load_state_dict(small["optimizer_state_dict"])  # as rsl_rl's PPO.load does
  assert opt.param_groups[0]["lr"] == pytest.approx(3.7e-4)
  for pid, st in ckpt["optimizer_state_dict"]["state"].items():
    for k in ("exp_avg", "exp_avg_sq"):
      got = opt.state[opt.param_groups[0]["params"][pid]][k]
      assert got.dtype == torch.float32
      assert torch.allclose(got, st[k], rtol=2 ** -8, atol=0)
      assert not torch.equal(got, st[k]) or st[k].abs().max() == 0  # really rounded: a test that can fail
    assert torch.equal(opt.state[opt.param_groups[0]["params"][pid]]["step"], st["step"])


def test_over_the_limit_the_moments_are_left_out_and_adam_keeps_its_learning_rate(tmp_path):
  ckpt, _, _ = _checkpoint(tmp_path / "model_41.pt", lr=2.5e-4)
  full = compact_checkpoint.compact(tmp_path / "model_41.pt", tmp_path / "a.pt")["bytes"]
  info = compact_checkpoint.compact(tmp_path / "model_41.pt", tmp_path / "b.pt", max_bytes=full - 1)
  assert info["moments"] == "dropped" and info["bytes"] < full
  small = torch.load(tmp_path / "b.pt", weights_only=False)
  opt = _fresh_adam()
  opt.load_state_dict(small["optimizer_state_dict"])
  assert opt.param_groups[0]["lr"] == pytest.approx(2.5e-4) and len(opt.state) == 0
  with pytest.raises(SystemExit, match="even without Adam's moments"):
    compact_checkpoint.compact(tmp_path / "model_41.pt", tmp_path / "c.pt", max_bytes=100)


def _work(tmp_path, last_iteration=9, iterations=10):
  work, out = tmp_path / "work", tmp_path / "out"
  work.mkdir(parents=True)
  out.mkdir(parents=True)
  wall = 123.4
  (work / "summary.json").write_text(json.dumps({
    "task": "Omnistair-Stairs-Unitree-G1", "device": "cuda:0", "num_envs": 4096, "iterations": iterations,
    "reward_weight_overrides": {}, "last_iteration": last_iteration, "wall_s": wall,
    "env_steps_per_s": iterations * 4096 * 24 / wall, "final_terrain_level": 1.5,
    "final_mean_episode_return": 2.0, "final_mean_episode_length": 300.0, "checkpoint": "x/model_9.pt"}))
  (work / "timings.tsv").write_text("train\t130.2\t0\ncompact\t1.5\t0\neval\t40.0\t0\n")
  (work / "compact.json").write_text(json.dumps({"bytes": 14_100_000, "moments": "bfloat16"}))
  (work / "bench.json").write_text(json.dumps({"steps_per_s": 5e5, "stock_steps_per_s": 6e5}))
  row = {"height": 0.05, "steps": 40, "hazards": 4, "riser_collisions": 4, "edge_landings": 0, "safe_rate": 0.9,
         "fell": 1}
  (out / "loco_eval.json").write_text(json.dumps({
    "task": "Omnistair-Stairs-Unitree-G1", "tread": 0.3, "duration_s": 10.0, "settle_s": 0.5, "repeats": 1,
    "safe_stepping": {"forward_ascent": [row]},
    "velocity_tracking": {"stair_height": 0.05, "command": 0.7, "dt": 0.02, "vx": [0.6] * 50}}))
  return work, out


def _record(work, out, *extra):
  return subprocess.run([sys.executable, str(OFFLINE / "stage_record.py"), str(work), str(out), "--gpu",
                         "NVIDIA H100 80GB HBM3", "--commit", "abc123", *map(str, extra)],
                        capture_output=True, text=True, cwd=REPO)


def test_the_stage_record_counts_iterations_env_steps_and_keeps_the_timings(tmp_path):
  work, out = _work(tmp_path)
  r = _record(work, out)
  assert r.returncode == 0, r.stderr
  rec = json.loads((out / "record.json").read_text())
  s = rec["stages"][0]
  assert (rec["iterations"], rec["env_steps"], rec["gpu"], rec["commit"]) == (10, 10 * 4096 * 24,
                                                                               "NVIDIA H100 80GB HBM3", "abc123")
  assert (s["first_iteration"], s["last_iteration"], s["wall_s"]) == (0, 9, 123.4)
  assert s["timings_s"]["train"] == {"s": 130.2, "rc": 0} and set(s["timings_s"]) == {"train", "compact", "eval"}
  assert rec["checkpoint"]["moments"] == "bfloat16" and rec["bench"]["steps_per_s"] == 5e5
  assert rec["eval"]["falls"] == 1
  # the next stage continues it
  work2, out2 = _work(tmp_path / "2", last_iteration=14, iterations=5)
  r = _record(work2, out2, "--previous", out / "record.json")
  assert r.returncode == 0, r.stderr
  rec2 = json.loads((out2 / "record.json").read_text())
  assert rec2["iterations"] == 15 and rec2["env_steps"] == 15 * 4096 * 24 and len(rec2["stages"]) == 2
  # a stage that did not start where the previous ended is refused
  work3, out3 = _work(tmp_path / "3", last_iteration=4, iterations=5)
  r = _record(work3, out3, "--previous", out / "record.json")
  assert r.returncode == 2 and "did not resume from it" in r.stderr and not (out3 / "record.json").exists()
