"""Reconstruction networks on the 28 x 20 grid: EGAU (Eq. (11)) and the late-branching baseline.

Both take ``height`` [B, NX, NY] (metres, 0 in invalid cells) and ``invalid`` [B, NX, NY] (bool or
0/1), with ``cell_inputs`` also a dict holding ``cell_offset`` [B, NX, NY, 2] when the network takes it
(``NetConfig.max_cell_offset``), and return ``(height_pred [B, NX, NY] metres, edge_logit [B, NX, NY])``.

Input normalisation (shared, recorded in the ONNX metadata): the network sees two channels,
``valid * height / height_scale`` and ``invalid``. With ``residual_input`` the height output is
``valid * height + height_scale * head``, i.e. the network predicts a correction of the measured
cells and the full height of the holes.

Four resolution levels, written top-down as in the paper (i = 1 is the bottleneck, i = 4 the full
28 x 20 resolution): 28 x 20 -> 14 x 10 -> 7 x 5 -> 4 x 3 (2 x 2 max-pooling, ceil mode).
Upsampling is bilinear (``U``) to the exact size of the skip feature.

EGAU (Edge-Guided Asymmetric U-Net): one encoder, an edge decoder and a height decoder::

  F_e^(1) = D_e^(1)(F_enc^(1))
  F_e^(i) = D_e^(i)([F_enc^(i), U(F_e^(i-1))])                       i = 2..4
  F_h^(1) = D_h^(1)([F_enc^(1), Phi^(1)(F_e^(1))])
  F_h^(i) = D_h^(i)([F_enc^(i), U(F_h^(i-1)), Phi^(i)(F_e^(i))])    i = 2..4   (Eq. (11))

``Phi`` is a 1 x 1 convolution + BN + ReLU aligning the edge features to the height stream. The
edge stream is narrower than the height stream (``edge_width_ratio``), hence "asymmetric".

Baseline (the multi-task U-Net of Song et al. 2025): the same encoder, one shared decoder, and the
height and edge heads split only after the last decoder level (a 3 x 3 conv block each).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Literal

import torch
import torch.nn.functional as F
import tyro
from torch import nn

from omnistair.errors import UserError

from omnistair.grid import GRID
from omnistair.perception.local_map import CELL_ARRAYS, network_cell_inputs, zero_cell_inputs



NEAR_STEP = 0.05
"""A measured cell borders a step when the measured heights of its 3 x 3 neighbourhood span more than
this (m; :func:`off_centre_cells`)."""


def off_centre_cells(height: torch.Tensor, invalid: torch.Tensor, offset: torch.Tensor, limit: float) -> torch.Tensor:
  """Measured cells [B, NX, NY] whose returns' centroid ``offset`` [B, NX, NY, 2] (cells) lies farther than
  ``limit`` from the centre and whose 3 x 3 neighbourhood holds measured heights more than
  :data:`NEAR_STEP` apart or an unmeasured cell: the cells whose height may come from a sliver of the
  next tread or whose own part the sensor did not see. On open flat ground, where sampling alone
  moves the centroid, none."""
  big = 1e4  # stands for infinity (finite for ONNX)
  pool = lambda x: F.max_pool2d(x[:, None], 3, stride=1, padding=1)[:, 0]  # noqa: E731  pads with -inf
  hi = pool(torch.where(invalid, torch.full_like(height, -big), height))
  lo = -pool(torch.where(invalid, torch.full_like(height, -big), -height))
  far = (offset * offset).sum(-1) > limit * limit
  beside = (hi - lo > NEAR_STEP) | (pool(invalid.to(height.dtype)) > 0)  # the grid's border is not a hole
  return far & ~invalid & beside


MODEL_WIDTH = {"egau": 26, "baseline": 30, "egau_light": 16}
"""Base width w of each model, whose levels are (w, 2w, 4w, 8w): 26 is the paper's EGAU (2.79 M
parameters), 30 puts the baseline within 10 % of it, 16 is the light EGAU for one CPU core."""


def doubling_widths(width: int) -> tuple[int, ...]:
  """Level widths (w, 2w, 4w, 8w), full resolution first: the width doubles at each 2 x 2 pooling."""
  return (width, 2 * width, 4 * width, 8 * width)


@dataclass(frozen=True)
class NetConfig:
  """A reconstruction network: its model, widths (levels from full resolution to the bottleneck) and the
  off-centre rule. A cell whose height comes from a sliver of the next tread has its returns off its
  centre: with max_cell_offset (cells; 0.25: the returns cover at most the far half of the cell) the
  measured cells whose return centroid (cell_offset) lies farther than that from the centre and that
  border a hole or a step (off_centre_cells) are taken as unmeasured, or with off_centre_input
  kept and marked in a third 0/1 input channel (the rule as a hint, not a verdict: beside the gaps of a
  sparse map most of them are right). Such a network needs cell_offset at every call."""

  model: Literal["egau", "baseline", "egau_light"] = "egau"
  """egau (Eq. (11), the paper's size), baseline (Song et al. 2025's late-branching U-Net) or egau_light."""
  encoder_channels: tyro.conf.Suppress[tuple[int, ...] | None] = None
  """Width of each level, full resolution first; None: the model's (w, 2w, 4w, 8w), :data:`MODEL_WIDTH`."""
  decoder_channels: tyro.conf.Suppress[tuple[int, ...] | None] = None
  """The decoder's widths; None: the encoder's."""
  edge_width_ratio: tyro.conf.Suppress[float] = 0.5
  """EGAU only: edge-decoder width / height-decoder width at every level."""
  height_scale: tyro.conf.Suppress[float] = 0.5
  """Metres per network unit for the height input and output."""
  residual_input: tyro.conf.Suppress[bool] = True
  """The height output corrects the measured heights (``valid * height + height_scale * head``)."""
  head_channels: tyro.conf.Suppress[int | None] = None
  """Baseline only: width of each late head's 3 x 3 conv block; None: the full-resolution width (EGAU: 32)."""
  max_cell_offset: float | None = None
  """Off-centre rule: a measured cell's largest return-centroid offset from its centre (cells); None: off."""
  off_centre_input: bool = False
  """Off-centre rule: mark the cells in a third input channel instead of taking them as unmeasured."""

  def __post_init__(self):
    if self.model not in MODEL_WIDTH:
      raise UserError(f"model must be one of {tuple(MODEL_WIDTH)}, got {self.model!r}")
    enc = doubling_widths(MODEL_WIDTH[self.model]) if self.encoder_channels is None else self.encoder_channels
    defaults = {"encoder_channels": enc, "decoder_channels": enc,
                "head_channels": enc[0] if self.model == "baseline" and enc else 32}
    for k, default in defaults.items():  # frozen: the defaults are resolved once, here
      v = getattr(self, k)
      object.__setattr__(self, k, default if v is None else tuple(v) if isinstance(v, list) else v)
    for name in ("encoder_channels", "decoder_channels"):
      ch = getattr(self, name)
      if not ch or not all(isinstance(c, int) and not isinstance(c, bool) and c >= 1 for c in ch):
        raise UserError(f"{name} must be positive integer widths, full resolution first; got {ch}")
    if len(self.encoder_channels) != len(self.decoder_channels):
      raise UserError("encoder_channels and decoder_channels must have one width per level, got "
                       f"{self.encoder_channels} and {self.decoder_channels}")
    if self.max_cell_offset is not None and not self.max_cell_offset > 0.0:
      raise UserError(f"max_cell_offset must be a positive number of cells or None, got {self.max_cell_offset}")
    if self.off_centre_input and self.max_cell_offset is None:
      raise UserError("off_centre_input needs max_cell_offset (the rule whose cells it marks)")

  @staticmethod
  def from_dict(d: dict) -> "NetConfig":
    """The config a checkpoint or an ONNX file records (``asdict``); the keys of options this omnistair
    does not have are accepted only holding the value that leaves them off."""
    d = dict(d)
    for key, off in RETIRED_OPTIONS.items():
      if key in d and d.pop(key) not in off:
        raise UserError(f"the network config sets {key!r}, an option omnistair does not have "
                         f"(the network cannot be built)")
    known = {f.name for f in fields(NetConfig)}
    unknown = sorted(set(d) - known)
    if unknown:
      raise UserError(f"the network config has unknown keys {unknown}")
    return NetConfig(**d)

  @property
  def runtime_inputs(self) -> tuple[str, ...]:
    """The cell inputs it needs at every call (:func:`~omnistair.perception.local_map.network_cell_inputs`)."""
    return network_cell_inputs(self.max_cell_offset)


RETIRED_OPTIONS = {"cell_inputs": ([], ()), "off_centre_beside_holes": (True,), "ceiling_margin": (None,),
                   "input_height_range": (False,)}
"""Keys a recorded network config may hold for options omnistair does not have, with the values that leave
them off (a config holding another value describes a network this code cannot build)."""


def egau_config(width: int = MODEL_WIDTH["egau"], **kw) -> NetConfig:
  """EGAU with widths (w, 2w, 4w, 8w)."""
  return NetConfig(model="egau", encoder_channels=doubling_widths(width), **kw)


def baseline_config(width: int = MODEL_WIDTH["baseline"], **kw) -> NetConfig:
  """Late-branching U-Net with widths (w, 2w, 4w, 8w) and heads of width w."""
  return NetConfig(model="baseline", encoder_channels=doubling_widths(width), **kw)


class ConvBlock(nn.Sequential):
  """Two (3 x 3 conv, BN, ReLU) layers."""

  def __init__(self, c_in: int, c_out: int):
    super().__init__(
      nn.Conv2d(c_in, c_out, 3, padding=1, bias=False), nn.BatchNorm2d(c_out), nn.ReLU(inplace=True),
      nn.Conv2d(c_out, c_out, 3, padding=1, bias=False), nn.BatchNorm2d(c_out), nn.ReLU(inplace=True),
    )


class Align(nn.Sequential):
  """Phi: 1 x 1 conv + BN + ReLU."""

  def __init__(self, c_in: int, c_out: int):
    super().__init__(nn.Conv2d(c_in, c_out, 1, bias=False), nn.BatchNorm2d(c_out), nn.ReLU(inplace=True))


def upsample(x: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
  """U: bilinear upsampling of x to the spatial size of ``like``."""
  return F.interpolate(x, size=like.shape[-2:], mode="bilinear", align_corners=False)


class Encoder(nn.Module):
  """Returns [F_enc^(4) (full res), F_enc^(3), F_enc^(2), F_enc^(1) (bottleneck)]."""

  def __init__(self, c_in: int, channels: tuple[int, ...]):
    super().__init__()
    blocks, prev = [], c_in
    for c in channels:
      blocks.append(ConvBlock(prev, c))
      prev = c
    self.blocks = nn.ModuleList(blocks)

  def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
    feats = []
    for k, block in enumerate(self.blocks):
      if k > 0:
        x = F.max_pool2d(x, 2, ceil_mode=True)
      x = block(x)
      feats.append(x)
    return feats


class _ReconNet(nn.Module):
  """Shared input/output normalisation."""

  def __init__(self, cfg: NetConfig):
    super().__init__()
    self.cfg = cfg
    self.encoder = Encoder(2 + int(cfg.off_centre_input), cfg.encoder_channels)

  def _inputs(self, height: torch.Tensor, invalid: torch.Tensor,
              cell_inputs: dict[str, torch.Tensor] | None) -> tuple[torch.Tensor, torch.Tensor]:
    for name in self.cfg.runtime_inputs:
      if cell_inputs is None or cell_inputs.get(name) is None:
        raise ValueError(f"this network takes the cell input {name!r} (cell_inputs); none was given")
    suspect = None
    if self.cfg.max_cell_offset is not None:
      off = cell_inputs["cell_offset"].to(height.dtype)  # [B, NX, NY, 2]
      suspect = off_centre_cells(height, invalid, off, self.cfg.max_cell_offset)
      if not self.cfg.off_centre_input:
        invalid = invalid | suspect
    inv = invalid.to(height.dtype)
    measured = height * (1.0 - inv)
    ch = [measured / self.cfg.height_scale, inv]
    if self.cfg.off_centre_input:
      ch.append(suspect.to(height.dtype))
    return torch.stack(ch, dim=1), measured

  def _height_out(self, head: torch.Tensor, measured: torch.Tensor) -> torch.Tensor:
    out = self.cfg.height_scale * head[:, 0]
    return measured + out if self.cfg.residual_input else out


class EGAU(_ReconNet):
  """Edge-Guided Asymmetric U-Net (Eq. (11))."""

  def __init__(self, cfg: NetConfig = egau_config()):
    super().__init__(cfg)
    enc = list(reversed(cfg.encoder_channels))  # level 1 (bottleneck) first
    dec = list(reversed(cfg.decoder_channels))
    edge = [max(4, round(c * cfg.edge_width_ratio)) for c in dec]
    self.edge_decoder = nn.ModuleList()
    self.height_decoder = nn.ModuleList()
    self.align = nn.ModuleList()
    for lvl in range(len(enc)):
      e_in = enc[lvl] + (edge[lvl - 1] if lvl > 0 else 0)
      self.edge_decoder.append(ConvBlock(e_in, edge[lvl]))
      self.align.append(Align(edge[lvl], edge[lvl]))
      h_in = enc[lvl] + (dec[lvl - 1] if lvl > 0 else 0) + edge[lvl]
      self.height_decoder.append(ConvBlock(h_in, dec[lvl]))
    self.height_head = nn.Conv2d(dec[-1], 1, 1)
    self.edge_head = nn.Conv2d(edge[-1], 1, 1)

  def forward(self, height: torch.Tensor, invalid: torch.Tensor,
              cell_inputs: dict[str, torch.Tensor] | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    x, measured = self._inputs(height, invalid, cell_inputs)
    skips = list(reversed(self.encoder(x)))  # F_enc^(1) .. F_enc^(4)
    f_e = f_h = None
    for lvl, skip in enumerate(skips):
      if lvl == 0:
        f_e = self.edge_decoder[0](skip)
        f_h = self.height_decoder[0](torch.cat([skip, self.align[0](f_e)], dim=1))
      else:
        f_e = self.edge_decoder[lvl](torch.cat([skip, upsample(f_e, skip)], dim=1))
        f_h = self.height_decoder[lvl](torch.cat([skip, upsample(f_h, skip), self.align[lvl](f_e)], dim=1))
    return self._height_out(self.height_head(f_h), measured), self.edge_head(f_e)[:, 0]


class LateBranchUNet(_ReconNet):
  """Baseline multi-task U-Net (Song et al. 2025): shared decoder, heads split at the end."""

  def __init__(self, cfg: NetConfig = baseline_config()):
    super().__init__(cfg)
    enc = list(reversed(cfg.encoder_channels))
    dec = list(reversed(cfg.decoder_channels))
    self.decoder = nn.ModuleList()
    for lvl in range(len(enc)):
      c_in = enc[lvl] + (dec[lvl - 1] if lvl > 0 else 0)
      self.decoder.append(ConvBlock(c_in, dec[lvl]))
    hc = cfg.head_channels

    def head() -> nn.Sequential:
      return nn.Sequential(nn.Conv2d(dec[-1], hc, 3, padding=1, bias=False), nn.BatchNorm2d(hc),
                           nn.ReLU(inplace=True), nn.Conv2d(hc, 1, 1))

    self.height_head = head()
    self.edge_head = head()

  def forward(self, height: torch.Tensor, invalid: torch.Tensor,
              cell_inputs: dict[str, torch.Tensor] | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    x, measured = self._inputs(height, invalid, cell_inputs)
    skips = list(reversed(self.encoder(x)))
    f = None
    for lvl, skip in enumerate(skips):
      f = self.decoder[lvl](skip if lvl == 0 else torch.cat([skip, upsample(f, skip)], dim=1))
    return self._height_out(self.height_head(f), measured), self.edge_head(f)[:, 0]


def mirror_cell_input(name: str, x: torch.Tensor) -> torch.Tensor:
  """A cell input [B, NX, NY, ...] of the left-right mirrored map (y -> -y: an offset's y flips sign,
  ``CellArray.xy_vector``)."""
  a = CELL_ARRAYS[name]
  x = x.flip(-1 - len(a.shape))  # NY
  return x * x.new_tensor([1.0, -1.0]) if a.xy_vector else x


def build_model(cfg: NetConfig) -> _ReconNet:
  return LateBranchUNet(cfg) if cfg.model == "baseline" else EGAU(cfg)


def count_parameters(model: nn.Module) -> int:
  return sum(p.numel() for p in model.parameters())


def count_macs(model: nn.Module) -> int:
  """Multiply-accumulates of the convolutions of one 28 x 20 frame (batch 1)."""
  macs = 0

  def hook(mod, inp, out):
    nonlocal macs
    k = mod.kernel_size[0] * mod.kernel_size[1]
    macs += out.numel() * (mod.in_channels // mod.groups) * k

  hs = [m.register_forward_hook(hook) for m in model.modules() if isinstance(m, nn.Conv2d)]
  was_training = model.training
  model.eval()
  with torch.no_grad():
    cells = {k: torch.from_numpy(v) for k, v in zero_cell_inputs(model.cfg.runtime_inputs, (1,)).items()}
    model(torch.zeros(1, *GRID.shape), torch.zeros(1, *GRID.shape), cells)
  model.train(was_training)
  for h in hs:
    h.remove()
  return macs
