"""Training of the reconstruction networks: fixed seeds, progress bar, TensorBoard, checkpoints, resume.

:class:`TrainConfig` (with its :class:`~omnistair.recon.models.NetConfig` and
:class:`~omnistair.recon.losses.LossConfig`) is the whole configuration of a run and validates
itself (a :class:`~omnistair.errors.UserError` naming the field: not the ValueError-derived
``UsageError``, which tyro would catch and redraw as a box instead of the CLI's one line);
``omnistair recon train`` is generated from it. A run directory holds ``last.pt`` (saved
every ``ckpt_every`` steps and at the end, resumable; :mod:`omnistair.recon.checkpoint`) and
TensorBoard event files (``tensorboard --logdir RUN``). With ``ema_decay`` the checkpoint also holds
an exponential moving average of the weights; keeping it does not change the trained weights: the
same seed gives the same ``model`` with or without it. The learning rate follows a linear warm-up
and a cosine decay over ``steps``; ``max_minutes`` stops early (the checkpoint records the step
reached) so a run fits a wall-clock budget.
"""

from __future__ import annotations

import math
import random
import re
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from omnistair import __version__
from omnistair.errors import UsageError, UserError
from omnistair.perception.metrics import map_metrics
from omnistair.recon.checkpoint import (CheckpointError, WeightAverage, checkpoint_net_config, load_checkpoint,
                                        save_checkpoint)
from omnistair.recon.dataset import DatasetError, FrameArrays, dataset_dirs, load_splits
from omnistair.recon.evaluate import predict
from omnistair.recon.losses import LossConfig, region_loss
from omnistair.recon.models import NetConfig, build_model, count_parameters, mirror_cell_input

_DEVICE = re.compile(r"auto|cpu|cuda(:\d+)?")


@dataclass(frozen=True)
class TrainConfig:
  """One training run of a reconstruction network."""

  data: str
  """Dataset directory, or several comma-separated (their train and val splits concatenated in order)."""
  out: str | None = None
  """Run directory, for last.pt and the TensorBoard logs (default runs/recon/<model>_<losses>)."""
  net: NetConfig = field(default_factory=NetConfig)
  loss: LossConfig = field(default_factory=LossConfig)
  steps: int = 2000
  """Optimiser steps (the cosine schedule spans them)."""
  batch_size: int = 64
  """Frames per step."""
  lr: float = 2e-3
  """Peak AdamW learning rate."""
  weight_decay: float = 1e-4
  """AdamW weight decay."""
  warmup_steps: int = 100
  """Steps of the linear learning-rate warm-up."""
  seed: int = 0
  """Seed of initialisation, batch sampling and augmentation."""
  device: str = "auto"
  """auto (CUDA when torch sees it), cpu, cuda or cuda:N."""
  threads: int = 0
  """torch intra-op threads on CPU (0: torch's default)."""
  val_frames: int = 1000
  """Validation frames (the first ones of the val split) scored every eval_every steps."""
  eval_every: int = 250
  """Score the validation frames every N steps."""
  ckpt_every: int = 250
  """Save last.pt every N steps (and at the end)."""
  max_minutes: float | None = None
  """Stop after this wall time (the checkpoint keeps the step reached)."""
  ema_decay: float | None = None
  """Also keep a moving average of the weights with this decay (e.g. 0.999), loaded as <out>/last.pt#ema."""
  flip_augment: bool = True
  """Mirror frames left-right (y -> -y) with probability 0.5."""
  resume: bool = False
  """Continue from <out>/last.pt."""
  progress: bool = True
  """Show a progress bar."""

  def __post_init__(self):
    if not dataset_dirs(self.data):
      raise UserError("data names no dataset directory")
    for name, low in (("steps", 1), ("batch_size", 1), ("warmup_steps", 0), ("threads", 0), ("val_frames", 0),
                      ("eval_every", 1), ("ckpt_every", 1)):
      if getattr(self, name) < low:
        raise UserError(f"{name} must be >= {low}, got {getattr(self, name)}")
    if not self.lr > 0.0 or not self.weight_decay >= 0.0:
      raise UserError(f"lr must be > 0 and weight_decay >= 0, got {self.lr} and {self.weight_decay}")
    if self.max_minutes is not None and not self.max_minutes >= 0.0:
      raise UserError(f"max_minutes must be >= 0 or None, got {self.max_minutes}")
    if self.ema_decay is not None and not 0.0 < self.ema_decay < 1.0:
      raise UserError(f"ema_decay must lie in (0, 1), got {self.ema_decay}")
    if not _DEVICE.fullmatch(self.device):
      raise UserError(f"device must be auto, cpu, cuda or cuda:N, got {self.device!r}")

  @property
  def run_dir(self) -> Path:
    return Path(self.out or f"runs/recon/{self.net.model}_{''.join(self.loss.terms)}")


def resolve_device(name: str) -> torch.device:
  if name == "auto":
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")
  if name.startswith("cuda") and not torch.cuda.is_available():
    raise UsageError(f"device {name} requested but torch sees no CUDA device")
  return torch.device(name)


def seed_everything(seed: int) -> None:
  random.seed(seed)
  np.random.seed(seed)
  torch.manual_seed(seed)


def lr_factor(cfg: TrainConfig, step: int) -> float:
  """The learning rate at ``step`` over the peak: linear warm-up, then a cosine decay to 5 %."""
  if step < cfg.warmup_steps:
    return (step + 1) / cfg.warmup_steps
  p = min(1.0, (step - cfg.warmup_steps) / max(1, cfg.steps - cfg.warmup_steps))
  return 0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * p))


@dataclass
class Run:
  """What a training run carries from step to step (and through a checkpoint)."""

  model: torch.nn.Module
  opt: torch.optim.Optimizer
  sched: torch.optim.lr_scheduler.LambdaLR
  gen: torch.Generator
  """Batch sampling and augmentation."""
  avg: WeightAverage | None
  step: int = 0
  history: list = field(default_factory=list)
  """Validation scores, one dict per evaluation."""
  wall_before: float = 0.0
  """Training time of the run before it was resumed (s)."""


def start_run(cfg: TrainConfig, device: torch.device) -> Run:
  """A fresh run, or (``resume`` with ``last.pt`` present) the run that checkpoint holds."""
  seed_everything(cfg.seed)
  model = build_model(cfg.net).to(device)
  opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
  avg = None if cfg.ema_decay is None else WeightAverage(model, cfg.ema_decay)
  run = Run(model, opt, torch.optim.lr_scheduler.LambdaLR(opt, lambda s: lr_factor(cfg, s)),
            torch.Generator().manual_seed(cfg.seed), avg)
  path = cfg.run_dir / "last.pt"
  if not (cfg.resume and path.exists()):
    return run
  _, ck = load_checkpoint(path, device)
  if checkpoint_net_config(ck, path) != cfg.net:
    raise CheckpointError(f"{path}: resume with a different network config")
  model.load_state_dict(ck["model"])
  opt.load_state_dict(ck["optimizer"])
  run.sched.load_state_dict(ck["scheduler"])
  run.gen.set_state(ck["sampler_rng"])
  torch.set_rng_state(ck["torch_rng"])
  run.step, run.history, run.wall_before = int(ck["step"]), list(ck["history"]), float(ck.get("wall_s", 0.0))
  if run.avg is not None:
    if not isinstance(ck.get("ema"), dict):
      raise CheckpointError(f"{path}: resume with ema_decay, but the run kept no weight average")
    run.avg = WeightAverage.from_dict(model, ck["ema"])
  return run


class Batches:
  """Random training batches on the device: frames drawn with replacement, mirrored left-right
  (y -> -y) with probability 0.5 under ``flip``; only the cell inputs the network takes."""

  def __init__(self, fr: FrameArrays, device: torch.device, cell_inputs: tuple[str, ...], size: int, flip: bool):
    t = lambda a: torch.from_numpy(a).to(device)  # noqa: E731
    self.raw, self.invalid, self.gt = t(fr.raw), t(fr.invalid), t(fr.gt)
    self.cells = {k: t(v) for k, v in fr.cell_inputs().items() if k in cell_inputs}
    self.size, self.flip = size, flip

  def __len__(self) -> int:
    return int(self.raw.shape[0])

  def draw(self, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, dict]:
    """(height, invalid, ground truth) [B, NX, NY] and the cell inputs {name: [B, NX, NY, ...]}."""
    idx = torch.randint(0, len(self), (self.size,), generator=gen)
    h, m, g = self.raw[idx], self.invalid[idx], self.gt[idx]
    c = {k: v[idx] for k, v in self.cells.items()}
    if self.flip:
      flip = torch.rand(self.size, generator=gen) < 0.5
      h, m, g = (torch.where(flip[:, None, None], x.flip(-1), x) for x in (h, m, g))
      c = {k: torch.where(flip.view(-1, *[1] * (v.ndim - 1)), mirror_cell_input(k, v), v) for k, v in c.items()}
    return h, m, g, c


def train_step(run: Run, batch: tuple, loss_cfg: LossConfig) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
  """One optimiser step on ``batch`` (:meth:`Batches.draw`); returns (L_total, {term: value})."""
  h, m, g, c = batch
  pred, logit = run.model(h, m, c)
  loss, terms = region_loss(pred, logit, g, loss_cfg, invalid=m)
  run.opt.zero_grad(set_to_none=True)
  loss.backward()
  run.opt.step()
  run.sched.step()
  if run.avg is not None:
    run.avg.update(run.model)
  run.step += 1
  return loss, terms


def validate(run: Run, fr: FrameArrays, device: torch.device, ema_model: torch.nn.Module | None) -> dict:
  """Table II metrics (SI) of the model on the validation frames, with the weight average's under
  ``"ema"`` when the run keeps one (loaded into ``ema_model``); leaves the model in train mode."""
  scores = map_metrics(predict(run.model, fr.raw, fr.invalid, fr.cell_inputs(), device=device)[0], fr.gt)
  run.model.train()
  if run.avg is not None:
    ema_model.load_state_dict(run.avg.state)
    scores["ema"] = map_metrics(predict(ema_model, fr.raw, fr.invalid, fr.cell_inputs(), device=device)[0], fr.gt)
  return {"step": run.step, **scores}


def checkpoint_state(run: Run, cfg: TrainConfig, train_frames: int, wall_s: float) -> dict:
  """What ``last.pt`` holds (:func:`~omnistair.recon.checkpoint.save_checkpoint`)."""
  return {
    "omnistair_version": __version__, "net_config": asdict(cfg.net), "loss_config": asdict(cfg.loss),
    "train_config": {**asdict(cfg), "out": str(cfg.run_dir)}, "model": run.model.state_dict(),
    "optimizer": run.opt.state_dict(), "scheduler": run.sched.state_dict(), "sampler_rng": run.gen.get_state(),
    "torch_rng": torch.get_rng_state(),
    "step": run.step, "history": run.history, "params": count_parameters(run.model), "train_frames": train_frames,
    "wall_s": wall_s, **({"ema": run.avg.as_dict()} if run.avg is not None else {}),
  }


def load_training_data(cfg: TrainConfig) -> tuple[FrameArrays, FrameArrays]:
  """(train, val) frames with the cell inputs the network takes; DatasetError when the data lacks one."""
  cells = cfg.net.runtime_inputs
  train_fr, val_fr = load_splits(cfg.data, "train", None, cells), load_splits(cfg.data, "val", cfg.val_frames, cells)
  if len(train_fr) == 0:
    raise DatasetError(f"{cfg.data}: the train split is empty")
  missing = [k for k in cells if k not in train_fr.cell_inputs() or (len(val_fr) and k not in val_fr.cell_inputs())]
  if missing:
    raise DatasetError(f"{cfg.data}: the data has no {', '.join(missing)}, which this network takes; "
                       "`omnistair data generate` (the pipeline source) writes it")
  return train_fr, val_fr


def train(cfg: TrainConfig) -> dict:
  """Train a model; returns a summary (run dir, steps, wall time, final val metrics)."""
  from torch.utils.tensorboard import SummaryWriter
  from tqdm import tqdm

  device = resolve_device(cfg.device)
  if cfg.threads > 0:
    torch.set_num_threads(cfg.threads)
  train_fr, val_fr = load_training_data(cfg)  # before anything is written
  out = cfg.run_dir
  out.mkdir(parents=True, exist_ok=True)
  ckpt_path = out / "last.pt"
  run = start_run(cfg, device)
  batches = Batches(train_fr, device, cfg.net.runtime_inputs, cfg.batch_size, cfg.flip_augment)
  writer = SummaryWriter(log_dir=str(out))
  writer.add_text("config", f"```\n{cfg}\nparams={count_parameters(run.model)}\n```", run.step)
  ema_model = build_model(cfg.net).to(device) if run.avg is not None else None
  t0 = time.perf_counter()
  wall = lambda: run.wall_before + time.perf_counter() - t0  # noqa: E731
  save = lambda: save_checkpoint(ckpt_path, checkpoint_state(run, cfg, len(batches), wall()))  # noqa: E731
  bar = tqdm(total=cfg.steps, initial=run.step, desc=f"train {cfg.net.model}", unit="step",
             disable=not cfg.progress)
  stopped_by_budget = False
  run.model.train()
  while run.step < cfg.steps:
    loss, terms = train_step(run, batches.draw(run.gen), cfg.loss)
    step = run.step
    bar.update(1)
    if step % 10 == 0 or step == 1:
      writer.add_scalar("loss/total", float(loss.detach()), step)
      for k, v in terms.items():
        writer.add_scalar(f"loss/{k}", float(v.detach()), step)
      writer.add_scalar("lr", run.sched.get_last_lr()[0], step)
      bar.set_postfix(loss=f"{float(loss.detach()):.3f}")
    if (step % cfg.eval_every == 0 or step == cfg.steps) and len(val_fr):
      run.history.append(validate(run, val_fr, device, ema_model))
      for group, scores in (("val", run.history[-1]), ("val_ema", run.history[-1].get("ema", {}))):
        for k, v in scores.items():
          if k not in ("step", "ema"):
            writer.add_scalar(f"{group}/{k}", v, step)
    budget_hit = cfg.max_minutes is not None and (time.perf_counter() - t0) / 60 >= cfg.max_minutes
    if step % cfg.ckpt_every == 0 or step == cfg.steps or budget_hit:
      save()
    if budget_hit and step < cfg.steps:
      stopped_by_budget = True
      break
  bar.close()
  save()
  writer.close()
  return {"run": str(out), "checkpoint": str(ckpt_path), "model": cfg.net.model,
          "params": count_parameters(run.model), "steps": run.step, "target_steps": cfg.steps,
          "stopped_by_budget": stopped_by_budget, "wall_s": wall(), "train_frames": len(batches),
          "val": run.history[-1] if run.history else None}
