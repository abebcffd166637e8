"""PPO settings of the stair tasks (rsl-rl-lib as pinned by mjlab)."""

from __future__ import annotations

from dataclasses import dataclass

from mjlab.rl import RslRlModelCfg, RslRlOnPolicyRunnerCfg, RslRlPpoAlgorithmCfg

MAP_CNN_CFG = {
  "output_channels": [16, 32, 32],
  "kernel_size": [5, 3, 3],
  "stride": [1, 2, 2],
  "padding": "zeros",
  "activation": "elu",
  "max_pool": False,
  "global_pool": "none",
}
"""CNN on the 5 x 28 x 20 map stack: 28x20 -> 28x20 -> 14x10 -> 7x5, 32 channels, flattened (1120)."""

MLP_CNN_MODEL = "omnistair.tasks.models:MlpCnnModel"


@dataclass
class MlpCnnModelCfg(RslRlModelCfg):
  """rsl_rl model config with the proprioceptive encoder of the paper's network."""

  encoder_hidden_dims: tuple[int, ...] = (256, 128)
  """MLP encoder on the proprioceptive vector; its last width is the feature size."""


def _algorithm() -> RslRlPpoAlgorithmCfg:
  return RslRlPpoAlgorithmCfg(
    value_loss_coef=1.0, use_clipped_value_loss=True, clip_param=0.2, entropy_coef=0.005,
    num_learning_epochs=5, num_mini_batches=4, learning_rate=1.0e-3, schedule="adaptive",
    gamma=0.99, lam=0.95, desired_kl=0.01, max_grad_norm=1.0,
  )


_DIST = {"class_name": "GaussianDistribution", "init_std": 1.0, "std_type": "scalar"}
_GROUPS = {"actor": ("actor", "actor_map"), "critic": ("critic", "critic_map")}


def stairs_ppo_runner_cfg(experiment_name: str = "g1_stairs") -> RslRlOnPolicyRunnerCfg:
  """Ours / Ours w/o penalty: MLP + CNN actor and critic with separate weights."""
  return RslRlOnPolicyRunnerCfg(
    actor=MlpCnnModelCfg(hidden_dims=(512, 256, 128), activation="elu", obs_normalization=True,
                         cnn_cfg=dict(MAP_CNN_CFG), class_name=MLP_CNN_MODEL, distribution_cfg=dict(_DIST)),
    critic=MlpCnnModelCfg(hidden_dims=(512, 256, 128), activation="elu", obs_normalization=True,
                          cnn_cfg=dict(MAP_CNN_CFG), class_name=MLP_CNN_MODEL),
    algorithm=_algorithm(),
    obs_groups=dict(_GROUPS),
    experiment_name=experiment_name,
    logger="tensorboard",
    save_interval=100,
    num_steps_per_env=24,
    max_iterations=12_000,
  )


def naive_ppo_runner_cfg() -> RslRlOnPolicyRunnerCfg:
  """Naive: the default MLP actor-critic on proprio + flattened map history."""
  return RslRlOnPolicyRunnerCfg(
    actor=RslRlModelCfg(hidden_dims=(512, 256, 128), activation="elu", obs_normalization=True,
                        distribution_cfg=dict(_DIST)),
    critic=RslRlModelCfg(hidden_dims=(512, 256, 128), activation="elu", obs_normalization=True),
    algorithm=_algorithm(),
    obs_groups=dict(_GROUPS),
    experiment_name="g1_stairs_naive",
    logger="tensorboard",
    save_interval=100,
    num_steps_per_env=24,
    max_iterations=12_000,
  )
