"""What a stair-task checkpoint holds: actor + critic parameters and Adam's two moments of each, ~21 MB."""

import pytest

import mjlab  # noqa: F401
from omnistair.tasks.checkpoint import checkpoint_size, observation_shapes

TASK = "Omnistair-Stairs-Unitree-G1"


def _linear(i, o):
  return i * o + o


def _conv(i, o, k):
  return i * o * k * k + o


def test_parameter_counts_and_checkpoint_bytes_of_the_cnn_task():
  r = checkpoint_size(TASK)
  assert r["observation_shapes"] == {"actor": [96], "actor_map": [5, 28, 20], "critic": [99],
                                     "critic_map": [5, 28, 20]}
  # By hand from rl_cfg: encoder (256, 128) on o_t, CNN 5->16 (5x5), 16->32 (3x3), 32->32 (3x3) to
  # 32 x 7 x 5 = 1120 features, head (512, 256, 128) on 128 + 1120; the actor's head ends in the 29
  # action means plus 29 std parameters (scalar std per action), the critic's in one value.
  cnn = _conv(5, 16, 5) + _conv(16, 32, 3) + _conv(32, 32, 3)
  head = _linear(128 + 1120, 512) + _linear(512, 256) + _linear(256, 128)
  actor = _linear(96, 256) + _linear(256, 128) + cnn + head + _linear(128, 29) + 29
  critic = _linear(99, 256) + _linear(256, 128) + cnn + head + _linear(128, 1)
  assert (actor, critic) == (881_114, 878_241)
  assert r["parameters"] == {"actor": actor, "critic": critic, "total": actor + critic}
  assert r["optimizer_moments"] == 2 * (actor + critic)  # Adam: exp_avg and exp_avg_sq per parameter
  # Parameters once, moments twice, float32: 12 bytes per parameter, plus the normalizers and pickling.
  floor = 12 * (actor + critic)
  assert floor <= r["checkpoint_bytes"] < 1.01 * floor
  assert 21.0e6 < r["checkpoint_bytes"] < 21.3e6


def test_the_naive_task_flattens_its_maps_into_a_larger_mlp():
  assert observation_shapes(flatten_maps=True)["actor_map"] == (2800,)
  r = checkpoint_size("Omnistair-Stairs-Naive-Unitree-G1")
  head = _linear(512, 256) + _linear(256, 128)
  assert r["parameters"]["actor"] == _linear(96 + 2800, 512) + head + _linear(128, 29) + 29
  assert r["parameters"]["critic"] == _linear(99 + 2800, 512) + head + _linear(128, 1)
  assert 12 * r["parameters"]["total"] <= r["checkpoint_bytes"] < 1.01 * 12 * r["parameters"]["total"]


@pytest.mark.slow
def test_the_counted_networks_are_the_ones_training_builds():
  """Against the real path: an env of the task and ``tools.make_runner`` (what ``loco train`` uses)."""
  from omnistair.tasks.tools import make_env, make_runner

  env = make_env(TASK, 1, "cpu", seed=0)
  try:
    dims = env.observation_manager.group_obs_dim
    assert {g: list(d) for g, d in dims.items()} == {g: list(s) for g, s in observation_shapes().items()}
    runner, _ = make_runner(env, TASK, None, "cpu", {"logger": "tensorboard", "upload_model": False})
    alg = runner.alg
    r = checkpoint_size(TASK)
    assert sum(p.numel() for p in alg.actor.parameters()) == r["parameters"]["actor"]
    assert sum(p.numel() for p in alg.critic.parameters()) == r["parameters"]["critic"]
  finally:
    env.close()


def test_the_training_script_and_docs_state_the_size_this_prints():
  from pathlib import Path

  root = Path(__file__).resolve().parents[2]
  mb = f"{checkpoint_size(TASK)['checkpoint_bytes'] / 1e6:.1f} MB"
  assert f"model.pt, {mb}" in (root / "scripts" / "gpu_train.sh").read_text()
  assert f"is {mb} for the two CNN tasks" in (root / "docs" / "loco.md").read_text()
