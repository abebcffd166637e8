"""Checkpoints of reconstruction training runs, and the weight average they may keep.

A run directory holds ``last.pt``: the network and loss configs, the training config, the model's
weights, the optimiser, scheduler and sampler state (so a run resumes exactly), the validation
history, and with ``TrainConfig.ema_decay`` an exponential moving average of the weights
(:class:`WeightAverage`, BatchNorm statistics included). ``RUN/last.pt#ema`` selects the average
wherever a checkpoint is accepted.
"""

from __future__ import annotations

from pathlib import Path

import torch

from omnistair.errors import InputFileError, UserError
from omnistair.recon.models import NetConfig, build_model

CKPT_FORMAT = "omnistair-recon-checkpoint"
CKPT_VERSION = 1
EMA_SUFFIX = "#ema"
"""Checkpoint path suffix that selects the weight average instead of the trained weights."""


class CheckpointError(InputFileError):
  """A checkpoint file is missing, corrupt or not a reconstruction checkpoint."""


class WeightAverage:
  """Exponential moving average of a model's state (parameters and BatchNorm statistics).

  The decay ramps up as ``min(decay, (1 + n) / (10 + n))`` after n updates, so early weights,
  far from the optimum, fade quickly; integer buffers (BatchNorm's batch counter) are copied.
  """

  def __init__(self, model: torch.nn.Module, decay: float):
    self.decay, self.updates = decay, 0
    self.state = {k: v.detach().clone() for k, v in model.state_dict().items()}

  @torch.no_grad()
  def update(self, model: torch.nn.Module) -> None:
    self.updates += 1
    d = min(self.decay, (1 + self.updates) / (10 + self.updates))
    for k, v in model.state_dict().items():
      avg = self.state[k]
      if avg.dtype.is_floating_point:
        avg.mul_(d).add_(v.detach(), alpha=1.0 - d)
      else:
        avg.copy_(v)

  def as_dict(self) -> dict:
    return {"decay": self.decay, "updates": self.updates, "state": self.state}

  @classmethod
  def from_dict(cls, model: torch.nn.Module, d: dict) -> "WeightAverage":
    avg = cls(model, float(d["decay"]))
    avg.updates = int(d["updates"])
    avg.state = {k: v.detach().clone() for k, v in d["state"].items()}
    return avg


def save_checkpoint(path: Path, state: dict) -> None:
  """Write ``state`` (with the format fields added) to ``path`` through a temporary file, so a run
  stopped mid-write keeps its previous checkpoint."""
  tmp = path.with_suffix(".tmp")
  torch.save({"format": CKPT_FORMAT, "version": CKPT_VERSION, **state}, tmp)
  tmp.replace(path)


def read_checkpoint(path: str | Path, device: str | torch.device = "cpu") -> tuple[dict, bool]:
  """(checkpoint dict, whether ``path`` asks for the weight average: ``RUN/last.pt#ema``), no model built.

  CheckpointError names what is wrong."""
  use_ema = str(path).endswith(EMA_SUFFIX)
  path = Path(str(path)[:-len(EMA_SUFFIX)] if use_ema else path)
  if not path.exists():
    raise CheckpointError(f"checkpoint not found: {path}")
  try:
    ck = torch.load(path, map_location=device, weights_only=True)
  except Exception as e:  # truncated zip, not a torch file, foreign pickle
    raise CheckpointError(f"{path}: corrupt or not a torch checkpoint ({type(e).__name__}: {str(e)[:200]})") from e
  if not isinstance(ck, dict) or ck.get("format") != CKPT_FORMAT:
    raise CheckpointError(f"{path}: not an omnistair reconstruction checkpoint (format field missing)")
  if use_ema and not isinstance(ck.get("ema"), dict):
    raise CheckpointError(f"{path}: has no weight average (#ema); train with ema_decay (--ema-decay) to keep one")
  return ck, use_ema


def checkpoint_net_config(ck: dict, path: str | Path) -> NetConfig:
  """The network config a checkpoint records; CheckpointError when it describes no network this code builds."""
  try:
    return NetConfig.from_dict(ck["net_config"])
  except (KeyError, TypeError, ValueError, UserError) as e:
    raise CheckpointError(f"{str(path).removesuffix(EMA_SUFFIX)}: unusable network config ({str(e)[:300]})") from e


def load_checkpoint(path: str | Path, device: str | torch.device = "cpu") -> tuple[torch.nn.Module, dict]:
  """(model in eval mode, checkpoint dict); ``RUN/last.pt#ema`` loads the weight average.

  CheckpointError names what is wrong."""
  ck, use_ema = read_checkpoint(path, device)
  model = build_model(checkpoint_net_config(ck, path))
  try:
    model.load_state_dict(ck["ema"]["state"] if use_ema else ck["model"])
  except (KeyError, TypeError, RuntimeError) as e:
    raise CheckpointError(f"{str(path).removesuffix(EMA_SUFFIX)}: checkpoint does not match its network config "
                          f"({str(e)[:300]})") from e
  model.to(device).eval()
  return model, ck
