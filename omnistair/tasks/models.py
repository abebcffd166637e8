"""The paper's actor/critic network: an MLP on the proprioceptive vector and a CNN on the
h x 28 x 20 map stack, features concatenated into the head (Fig. 2 (A)).

Plugged into rsl_rl through ``class_name = "omnistair.tasks.models:MlpCnnModel"``; it extends
rsl_rl's ``CNNModel`` (whose head sees the raw 1D observations) with the proprioceptive encoder.
"""

from __future__ import annotations

import copy

import torch
import torch.nn as nn
from rsl_rl.models.cnn_model import CNNModel
from rsl_rl.models.mlp_model import MLPModel
from rsl_rl.modules import MLP, HiddenState
from rsl_rl.utils import resolve_nn_activation
from tensordict import TensorDict


class MlpCnnModel(CNNModel):
  """MLP(proprio) || CNN(maps) -> MLP head (-> distribution for the actor)."""

  def __init__(
    self,
    obs: TensorDict,
    obs_groups: dict[str, list[str]],
    obs_set: str,
    output_dim: int,
    hidden_dims: tuple[int, ...] | list[int] = (256, 128),
    activation: str = "elu",
    obs_normalization: bool = False,
    distribution_cfg: dict | None = None,
    cnn_cfg: dict | None = None,
    cnns: nn.ModuleDict | dict[str, nn.Module] | None = None,
    encoder_hidden_dims: tuple[int, ...] | list[int] = (256, 128),
  ) -> None:
    if len(encoder_hidden_dims) < 1:
      raise ValueError("encoder_hidden_dims needs at least one layer")
    self._encoder_dims = tuple(int(d) for d in encoder_hidden_dims)
    super().__init__(obs, obs_groups, obs_set, output_dim, hidden_dims, activation, obs_normalization,
                     distribution_cfg, cnn_cfg, cnns)
    self.encoder = nn.Sequential(
      MLP(self.obs_dim, self._encoder_dims[-1], list(self._encoder_dims[:-1]), activation),
      resolve_nn_activation(activation),
    )

  def _get_latent_dim(self) -> int:
    return self._encoder_dims[-1] + self.cnn_latent_dim

  def get_latent(self, obs: TensorDict, masks: torch.Tensor | None = None,
                 hidden_state: HiddenState = None) -> torch.Tensor:
    latent_cnn = torch.cat([self.cnns[g](obs[g]) for g in self.obs_groups_2d], dim=-1)
    latent_1d = self.encoder(MLPModel.get_latent(self, obs))
    return torch.cat([latent_1d, latent_cnn], dim=-1)

  def as_jit(self) -> nn.Module:
    return _ExportMlpCnnModel(self)

  def as_onnx(self, verbose: bool = False) -> nn.Module:
    return _ExportMlpCnnModel(self)


class _ExportMlpCnnModel(nn.Module):
  """Deterministic export copy: inputs (obs_1d [1, D], map stacks [1, C, H, W]...) -> actions."""

  def __init__(self, model: MlpCnnModel) -> None:
    super().__init__()
    self.obs_normalizer = copy.deepcopy(model.obs_normalizer)
    self.encoder = copy.deepcopy(model.encoder)
    self.cnns = nn.ModuleList([copy.deepcopy(model.cnns[g]) for g in model.obs_groups_2d])
    self.mlp = copy.deepcopy(model.mlp)
    self.deterministic_output = (model.distribution.as_deterministic_output_module()
                                 if model.distribution is not None else nn.Identity())
    self.obs_groups_2d = list(model.obs_groups_2d)
    self.obs_dims_2d = [tuple(d) for d in model.obs_dims_2d]
    self.obs_channels_2d = list(model.obs_channels_2d)
    self.obs_dim_1d = int(model.obs_dim)

  def forward(self, obs_1d: torch.Tensor, *obs_2d: torch.Tensor) -> torch.Tensor:
    latent = [self.encoder(self.obs_normalizer(obs_1d))]
    for i, cnn in enumerate(self.cnns):
      latent.append(cnn(obs_2d[i]))
    return self.deterministic_output(self.mlp(torch.cat(latent, dim=-1)))

  @torch.jit.export
  def reset(self) -> None:
    """No recurrent state."""

  def get_dummy_inputs(self) -> tuple[torch.Tensor, ...]:
    maps = [torch.zeros(1, c, *hw) for c, hw in zip(self.obs_channels_2d, self.obs_dims_2d)]
    return (torch.zeros(1, self.obs_dim_1d), *maps)

  @property
  def input_names(self) -> list[str]:
    return ["obs", *self.obs_groups_2d]

  @property
  def output_names(self) -> list[str]:
    return ["actions"]
