"""Training loop of the reconstruction networks: fixed seeds, progress bar, TensorBoard, checkpoints, resume.

A run directory holds ``last.pt`` (saved every ``ckpt_every`` steps and at the end, resumable)
and TensorBoard event files (``tensorboard --logdir RUN``). With ``ema_decay`` the checkpoint also
holds an exponential moving average of the weights (BatchNorm statistics included); load it as
``RUN/last.pt#ema`` wherever a checkpoint is accepted. Keeping the average does not change the
trained weights: the same seed gives the same ``model`` with or without it. The learning rate follows a linear
warm-up and a cosine decay over ``steps``; ``max_minutes`` stops early (the checkpoint records
the step reached) so a run fits a wall-clock budget.
"""

from __future__ import annotations

import dataclasses
import math
import random
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from omnistair import __version__
from omnistair.errors import InputFileError
from omnistair.grid import GRID
from omnistair.perception.metrics import map_metrics
from omnistair.recon.dataset import DatasetError, FrameArrays, load_splits
from omnistair.recon.losses import LOSS_TERMS, LossConfig, region_loss
from omnistair.recon.models import (NetConfig, build_model, count_parameters, default_config, doubling_widths,
                                     mirror_cell_input)

CKPT_FORMAT = "omnistair-recon-checkpoint"
CKPT_VERSION = 1


class CheckpointError(InputFileError):
  """A checkpoint file is missing, corrupt or not a reconstruction checkpoint."""


@dataclass(frozen=True)
class TrainConfig:
  data: str
  out: str = "runs/recon/egau"
  model: str = "egau"
  """egau, baseline or egau_light."""
  width: int | None = None
  """Override the base width (w, 2w, 4w, 8w) of the model."""
  channels: tuple[int, ...] | None = None
  """Override the width of every level, full resolution first (encoder and decoder alike; overrides
  ``width``): e.g. (16, 32, 96, 224), the paper's parameter budget with 57 % of the multiply-adds and
  widths that are multiples of 16 (:mod:`omnistair.recon.padding`); faster, less accurate (docs/recon.md)."""
  decoder_channels: tuple[int, ...] | None = None
  """Override the decoder's widths alone, full resolution first (after ``channels``/``width``)."""
  loss: LossConfig = field(default_factory=LossConfig)
  steps: int = 2000
  batch_size: int = 64
  lr: float = 2e-3
  weight_decay: float = 1e-4
  warmup_steps: int = 100
  seed: int = 0
  device: str = "auto"
  threads: int = 0
  """torch intra-op threads on CPU (0: torch default)."""
  train_frames: int | None = None
  """Use only the first N training frames."""
  val_frames: int = 1000
  eval_every: int = 250
  ckpt_every: int = 250
  max_minutes: float | None = None
  ema_decay: float | None = None
  """Keep an exponential moving average of the weights with this decay (e.g. 0.999), or none."""
  max_cell_offset: float | None = None
  """Take cells whose returns lie off-centre as unmeasured (``NetConfig.max_cell_offset``, cells)."""
  off_centre_input: bool = False
  """``NetConfig.off_centre_input``: mark the rule's cells in an input channel instead of emptying them."""
  flip_augment: bool = True
  """Mirror frames left-right (y -> -y) with probability 0.5."""
  resume: bool = False
  progress: bool = True


def net_config_for(cfg: TrainConfig) -> NetConfig:
  net = dataclasses.replace(default_config(cfg.model), max_cell_offset=cfg.max_cell_offset,
                            off_centre_input=cfg.off_centre_input)
  n_levels = len(net.encoder_channels)
  if cfg.width is not None or cfg.channels is not None:
    ch = _level_widths(tuple(cfg.channels) if cfg.channels is not None else doubling_widths(cfg.width), n_levels,
                       "channels")
    net = dataclasses.replace(net, encoder_channels=ch, decoder_channels=ch,
                              head_channels=ch[0] if net.model == "baseline" else net.head_channels)
  if cfg.decoder_channels is not None:
    net = dataclasses.replace(net, decoder_channels=_level_widths(tuple(cfg.decoder_channels), n_levels,
                                                                  "decoder_channels"))
  return net


def _level_widths(ch: tuple, n_levels: int, name: str) -> tuple[int, ...]:
  """``ch`` when it holds ``n_levels`` positive integer widths; else a ValueError naming ``name``."""
  if len(ch) != n_levels or not all(isinstance(c, int) and c >= 1 for c in ch):
    raise ValueError(f"{name} must be {n_levels} positive widths, full resolution first; got {ch}")
  return ch


def resolve_device(name: str) -> torch.device:
  if name == "auto":
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")
  if name.startswith("cuda") and not torch.cuda.is_available():
    raise RuntimeError("device cuda requested but torch sees no CUDA device")
  return torch.device(name)


def seed_everything(seed: int) -> None:
  random.seed(seed)
  np.random.seed(seed)
  torch.manual_seed(seed)


def _tensors(fr: FrameArrays, device: torch.device, names: tuple[str, ...] = ()) -> tuple:
  """(raw, invalid, gt, {name: cell input} of the ``names`` present) on the device."""
  cells = {k: torch.from_numpy(v).to(device) for k, v in fr.cell_inputs().items() if k in names}
  return (torch.from_numpy(fr.raw).to(device), torch.from_numpy(fr.invalid).to(device),
          torch.from_numpy(fr.gt).to(device), cells)


@torch.no_grad()
def predict(model: torch.nn.Module, raw: np.ndarray, invalid: np.ndarray,
            cell_inputs: dict[str, np.ndarray] | None = None, batch: int = 512,
            device: torch.device | str = "cpu") -> tuple[np.ndarray, np.ndarray]:
  """(height, edge probability) float32 [N, NX, NY] of a model in eval mode; ``cell_inputs`` (by name,
  [N, NX, NY(, 2)]) go to the network, which uses those it takes (``NetConfig.cell_inputs``)."""
  model.eval()
  hs, es = [], []
  for s in range(0, len(raw), batch):
    cells = {k: torch.from_numpy(v[s:s + batch]).to(device) for k, v in (cell_inputs or {}).items()}
    h, e = model(torch.from_numpy(raw[s:s + batch]).to(device), torch.from_numpy(invalid[s:s + batch]).to(device),
                 cells)
    hs.append(h.float().cpu().numpy())
    es.append(torch.sigmoid(e).float().cpu().numpy())
  if not hs:
    return np.zeros((0,) + GRID.shape, np.float32), np.zeros((0,) + GRID.shape, np.float32)
  return np.concatenate(hs), np.concatenate(es)


def _loss_config_from(d: dict) -> LossConfig:
  d = dict(d)
  d["terms"] = tuple(d["terms"])
  return LossConfig(**d)


def _net_config_from(d: dict) -> NetConfig:
  return NetConfig.from_dict(d)


class WeightAverage:
  """Exponential moving average of a model's state (parameters and BatchNorm statistics).

  The decay ramps up as ``min(decay, (1 + n) / (10 + n))`` after n updates, so early weights,
  far from the optimum, fade quickly; integer buffers (BatchNorm's batch counter) are copied.
  """

  def __init__(self, model: torch.nn.Module, decay: float):
    if not 0.0 < decay < 1.0:
      raise ValueError(f"ema_decay must lie in (0, 1), got {decay}")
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


EMA_SUFFIX = "#ema"
"""Checkpoint path suffix that selects the weight average instead of the trained weights."""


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


def load_checkpoint(path: str | Path, device: str | torch.device = "cpu") -> tuple[torch.nn.Module, dict]:
  """(model in eval mode, checkpoint dict); ``RUN/last.pt#ema`` loads the weight average.

  CheckpointError names what is wrong."""
  ck, use_ema = read_checkpoint(path, device)
  try:
    model = build_model(_net_config_from(ck["net_config"]))
    model.load_state_dict(ck["ema"]["state"] if use_ema else ck["model"])
  except (KeyError, TypeError, RuntimeError, ValueError) as e:
    raise CheckpointError(f"{str(path).removesuffix(EMA_SUFFIX)}: checkpoint does not match its network config "
                          f"({str(e)[:300]})") from e
  model.to(device).eval()
  return model, ck


def evaluate_arrays(model: torch.nn.Module, fr: FrameArrays, device: torch.device | str = "cpu") -> dict[str, float]:
  pred, _ = predict(model, fr.raw, fr.invalid, fr.cell_inputs(), device=device)
  return map_metrics(pred, fr.gt)


def _lr_lambda(cfg: TrainConfig):
  def f(step: int) -> float:
    if step < cfg.warmup_steps:
      return (step + 1) / cfg.warmup_steps
    p = min(1.0, (step - cfg.warmup_steps) / max(1, cfg.steps - cfg.warmup_steps))
    return 0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * p))
  return f


def train(cfg: TrainConfig) -> dict:
  """Train a model; returns a summary (run dir, steps, wall time, final val metrics)."""
  from torch.utils.tensorboard import SummaryWriter
  from tqdm import tqdm

  device = resolve_device(cfg.device)
  if cfg.threads > 0:
    torch.set_num_threads(cfg.threads)
  net = net_config_for(cfg)  # before anything is written: a bad width is refused with no run directory left
  out = Path(cfg.out)
  out.mkdir(parents=True, exist_ok=True)
  ckpt_path = out / "last.pt"
  seed_everything(cfg.seed)
  model = build_model(net).to(device)
  opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
  sched = torch.optim.lr_scheduler.LambdaLR(opt, _lr_lambda(cfg))
  gen = torch.Generator().manual_seed(cfg.seed)
  avg = WeightAverage(model, cfg.ema_decay) if cfg.ema_decay is not None else None
  step, history, elapsed_before = 0, [], 0.0
  if cfg.resume and ckpt_path.exists():
    _, ck = load_checkpoint(ckpt_path, device)
    if asdict(_net_config_from(ck["net_config"])) != asdict(net):  # keys added since default as before
      raise CheckpointError(f"{ckpt_path}: resume with a different network config")
    model.load_state_dict(ck["model"])
    opt.load_state_dict(ck["optimizer"])
    sched.load_state_dict(ck["scheduler"])
    gen.set_state(ck["sampler_rng"])
    torch.set_rng_state(ck["torch_rng"])
    step, history, elapsed_before = int(ck["step"]), list(ck["history"]), float(ck.get("wall_s", 0.0))
    if avg is not None:
      if not isinstance(ck.get("ema"), dict):
        raise CheckpointError(f"{ckpt_path}: resume with ema_decay, but the run kept no weight average")
      avg = WeightAverage.from_dict(model, ck["ema"])

  train_fr = load_splits(cfg.data, "train", cfg.train_frames, net.runtime_inputs)  # only the cell inputs it takes
  val_fr = load_splits(cfg.data, "val", cfg.val_frames, net.runtime_inputs)
  if len(train_fr) == 0:
    raise ValueError(f"{cfg.data}: the train split is empty")
  missing = [k for k in net.runtime_inputs
             if k not in train_fr.cell_inputs() or (len(val_fr) and k not in val_fr.cell_inputs())]
  if missing:
    raise DatasetError(f"{cfg.data}: the data has no {', '.join(missing)}, which this network takes; "
                       "`omnistair data generate` (the pipeline source) writes it")
  raw, inv, gt, cells = _tensors(train_fr, device, net.runtime_inputs)
  n = len(train_fr)
  writer = SummaryWriter(log_dir=str(out))
  writer.add_text("config", f"```\n{cfg}\n{net}\nparams={count_parameters(model)}\n```", step)

  def save() -> None:
    torch.save({
      "format": CKPT_FORMAT, "version": CKPT_VERSION, "omnistair_version": __version__,
      "net_config": asdict(net), "loss_config": asdict(cfg.loss),
      "train_config": {k: v for k, v in asdict(cfg).items() if k != "loss"},
      "model": model.state_dict(), "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
      "sampler_rng": gen.get_state(), "torch_rng": torch.get_rng_state(), "step": step,
      "history": history, "params": count_parameters(model), "train_frames": n,
      "wall_s": elapsed_before + (time.perf_counter() - t0),
      **({"ema": avg.as_dict()} if avg is not None else {}),
    }, ckpt_path.with_suffix(".tmp"))
    ckpt_path.with_suffix(".tmp").replace(ckpt_path)

  ema_model = build_model(net).to(device) if avg is not None else None
  t0 = time.perf_counter()
  bar = tqdm(total=cfg.steps, initial=step, desc=f"train {net.model}", unit="step", disable=not cfg.progress)
  stopped_by_budget = False
  model.train()
  while step < cfg.steps:
    idx = torch.randint(0, n, (cfg.batch_size,), generator=gen)
    h, m, g = raw[idx], inv[idx], gt[idx]
    c = {k: v[idx] for k, v in cells.items()}  # only those the network takes
    if cfg.flip_augment:
      flip = torch.rand(cfg.batch_size, generator=gen) < 0.5
      h = torch.where(flip[:, None, None], h.flip(-1), h)
      m = torch.where(flip[:, None, None], m.flip(-1), m)
      g = torch.where(flip[:, None, None], g.flip(-1), g)
      c = {k: torch.where(flip.view(-1, *[1] * (v.ndim - 1)), mirror_cell_input(k, v), v) for k, v in c.items()}
    pred, logit = model(h, m, c)
    loss, terms = region_loss(pred, logit, g, cfg.loss, invalid=m)
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()
    sched.step()
    if avg is not None:
      avg.update(model)
    step += 1
    bar.update(1)
    if step % 10 == 0 or step == 1:
      writer.add_scalar("loss/total", float(loss.detach()), step)
      for k, v in terms.items():
        writer.add_scalar(f"loss/{k}", float(v.detach()), step)
      writer.add_scalar("lr", sched.get_last_lr()[0], step)
      bar.set_postfix(loss=f"{float(loss.detach()):.3f}")
    if step % cfg.eval_every == 0 or step == cfg.steps:
      if len(val_fr):
        vm = evaluate_arrays(model, val_fr, device)
        model.train()
        for k, v in vm.items():
          writer.add_scalar(f"val/{k}", v, step)
        if avg is not None:
          ema_model.load_state_dict(avg.state)
          vm["ema"] = evaluate_arrays(ema_model, val_fr, device)
          for k, v in vm["ema"].items():
            writer.add_scalar(f"val_ema/{k}", v, step)
        history.append({"step": step, **vm})
    budget_hit = cfg.max_minutes is not None and (time.perf_counter() - t0) / 60 >= cfg.max_minutes
    if step % cfg.ckpt_every == 0 or step == cfg.steps or budget_hit:
      save()
    if budget_hit and step < cfg.steps:
      stopped_by_budget = True
      break
  bar.close()
  save()
  writer.close()
  return {"run": str(out), "checkpoint": str(ckpt_path), "model": net.model, "params": count_parameters(model),
          "steps": step, "target_steps": cfg.steps, "stopped_by_budget": stopped_by_budget,
          "wall_s": elapsed_before + time.perf_counter() - t0, "train_frames": n,
          "val": history[-1] if history else None}


ABLATION_ROWS = (
  ("Baseline", "baseline", ("h", "e")),
  ("EGAU", "egau", ("h", "e")),
  ("EGAU +Lr", "egau", ("h", "e", "r")),
  ("EGAU +Lr+Ls", "egau", ("h", "e", "r", "s")),
  ("EGAU +Lr+Ls+Lg", "egau", LOSS_TERMS),
)
"""The five rows of Table II: (label, model, loss terms)."""
