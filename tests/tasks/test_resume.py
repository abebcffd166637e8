"""Resuming `loco train` continues the run: iteration count, learning rate and Adam's state, observation
normalizers and terrain levels (omnistair.tasks.tools.resume_training)."""

import copy
from types import SimpleNamespace

import pytest
import torch

from omnistair.tasks import tools

TASK = "Omnistair-Stairs-Unitree-G1"


def _fake_terrain(levels, types, rows=10, cols=3):
  origins = torch.stack(torch.meshgrid(torch.arange(rows).float(), torch.arange(cols).float(), indexing="ij"), -1)
  origins = torch.cat([origins, torch.zeros(rows, cols, 1)], -1)  # [rows, cols, 3]: (level, type, 0)
  n = len(levels)
  return SimpleNamespace(terrain_levels=torch.tensor(levels), terrain_types=torch.tensor(types),
                         terrain_origins=origins, env_origins=torch.zeros(n, 3))


def test_same_number_of_envs_gets_each_env_its_saved_level_type_and_origin():
  t = _fake_terrain([0, 0, 0, 0], [0, 0, 1, 2])
  tools.restore_terrain_levels(t, torch.tensor([3, 9, 12, 1]), torch.tensor([2, 0, 1, 2]))
  assert t.terrain_levels.tolist() == [3, 9, 9, 1]  # 12 is beyond the 10 rows: clipped to the top row
  assert t.terrain_types.tolist() == [2, 0, 1, 2]
  assert t.env_origins[:, :2].tolist() == [[3, 2], [9, 0], [9, 1], [1, 2]]


def test_another_number_of_envs_keeps_its_columns_and_takes_their_saved_levels_in_turn():
  t = _fake_terrain([0] * 6, [0, 0, 0, 1, 1, 2])
  # saved: column 0 at levels 4 and 7, column 1 at 2, column 2 nobody
  tools.restore_terrain_levels(t, torch.tensor([4, 2, 7]), torch.tensor([0, 1, 0]))
  assert t.terrain_types.tolist() == [0, 0, 0, 1, 1, 2]
  assert t.terrain_levels.tolist() == [4, 7, 4, 2, 2, 0]
  assert t.env_origins[:, :2].tolist() == [[4, 0], [7, 0], [4, 0], [2, 1], [2, 1], [0, 2]]


@pytest.mark.slow
def test_a_resumed_run_continues_iteration_lr_adam_normalizers_and_terrain_levels(tmp_path, monkeypatch):
  first = tools.train(TASK, num_envs=4, max_iterations=2, minutes=None, log_dir=str(tmp_path / "a"),
                      device="cpu", num_steps_per_env=4)
  saved = torch.load(first["checkpoint"], map_location="cpu", weights_only=False)
  assert saved["iter"] == 1 and first["last_iteration"] == 1  # iterations 0 and 1
  infos = saved["infos"]
  assert infos["terrain_levels"].shape == infos["terrain_types"].shape == (4,)
  # Make the saved state differ from whatever a fresh run would start with.
  for g in saved["optimizer_state_dict"]["param_groups"]:
    g["lr"] = 3.7e-4
  infos["terrain_levels"] = torch.tensor([3, 1, 4, 1])
  edited = tmp_path / "edited.pt"
  torch.save(saved, edited)
  norm_keys = [k for k in saved["actor_state_dict"] if "obs_normalizer" in k]
  assert norm_keys and float(saved["actor_state_dict"][next(k for k in norm_keys if k.endswith("count"))]) > 0

  seen = {}
  original = tools.resume_training

  def spy(runner, env, *args):
    original(runner, env, *args)
    terrain = env.scene.terrain
    seen.update(it=runner.current_learning_iteration, lr=runner.alg.learning_rate, counter=env.common_step_counter,
                actor={k: v.detach().cpu().clone() for k, v in runner.alg.actor.state_dict().items()},
                adam=copy.deepcopy(runner.alg.optimizer.state_dict()), levels=terrain.terrain_levels.cpu().clone(),
                types=terrain.terrain_types.cpu().clone(), origins=terrain.env_origins.cpu().clone(),
                expected_origins=terrain.terrain_origins[terrain.terrain_levels, terrain.terrain_types].cpu(),
                base_xy=env.scene["robot"].data.root_link_pos_w[:, :2].cpu().clone())

  monkeypatch.setattr(tools, "resume_training", spy)
  second = tools.train(TASK, num_envs=4, max_iterations=1, minutes=None, log_dir=str(tmp_path / "b"),
                       resume=str(edited), device="cpu", num_steps_per_env=4)
  assert seen["it"] == 2  # the next iteration, not iteration 1 again
  assert seen["counter"] == infos["env_state"]["common_step_counter"] > 0  # mjlab's step counter (curricula)
  assert seen["lr"] == pytest.approx(3.7e-4) and all(g["lr"] == pytest.approx(3.7e-4)
                                                      for g in seen["adam"]["param_groups"])
  for pid, st in saved["optimizer_state_dict"]["state"].items():
    for k in ("exp_avg", "exp_avg_sq"):
      assert torch.equal(seen["adam"]["state"][pid][k].cpu(), st[k])
  for k in norm_keys:
    assert torch.equal(seen["actor"][k], saved["actor_state_dict"][k]), k
  assert seen["levels"].tolist() == [3, 1, 4, 1]
  assert torch.equal(seen["types"], infos["terrain_types"])
  assert torch.equal(seen["origins"], seen["expected_origins"])
  # the envs were reset onto the restored origins (spawn pose range is well under 2 m)
  assert float((seen["base_xy"] - seen["origins"][:, :2]).norm(dim=1).max()) < 2.0
  assert second["last_iteration"] == 2 and second["iterations"] == 1
  with open(tmp_path / "b" / "terrain_levels.csv") as f:
    assert f.read().splitlines()[1].split(",")[0] == "2"
  resumed = torch.load(second["checkpoint"], map_location="cpu", weights_only=False)
  assert resumed["iter"] == 2 and resumed["infos"]["terrain_levels"].shape == (4,)
