"""`omnistair recon train`: the flags are :class:`~omnistair.recon.train.TrainConfig`'s fields."""

from __future__ import annotations

from typing import Annotated

import tyro

from omnistair.cli.output import dumps
from omnistair.recon.train import TrainConfig


def train(cfg: Annotated[TrainConfig, tyro.conf.OmitArgPrefixes, tyro.conf.arg(name="")]) -> int:
  """Train EGAU or the late-branching baseline on a dataset from `omnistair data generate`; prints the
  run's summary (JSON). The run directory holds last.pt (resumable; RUN/last.pt#ema is the weight
  average with --ema-decay) and the TensorBoard logs; `omnistair recon export` makes the ONNX file.
  """
  from omnistair.recon.train import train as run_train

  print(dumps(run_train(cfg), indent=1))
  return 0
