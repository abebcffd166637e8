"""The Sobel operator on torch height maps, for the reconstruction losses and the stepping penalty.

One operator, the 3 x 3 Sobel kernels normalised by 8 * spacing so that a plane of slope s reads s
(m/m), x along the first grid axis; :func:`sobel_interior` is it. The losses take maps with
replicated borders (:func:`sobel_xy`, as :func:`omnistair.perception.metrics.sobel_xy`), the stepping
penalty the interior of a patch around a foot. Thresholds compare squares (:func:`exceeds`), so a
mask is the same on every CPU.

:func:`omnistair.perception.metrics.sobel_xy` is the same operator in numpy and float64: the
perception layer (metrics, data generation, evaluation) runs without torch, and this one must run
on the training device inside autograd.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from omnistair.grid import RESOLUTION


def sobel_interior(h: torch.Tensor, spacing: float) -> tuple[torch.Tensor, torch.Tensor]:
  """Sobel estimate of (dh/dx, dh/dy) on the interior cells; [..., P, Q] -> 2 x [..., P-2, Q-2]."""
  # Separable Sobel by slicing (no conv kernels: cheaper for tiny patches on CPU and CUDA).
  d_i = h[..., 2:, :] - h[..., :-2, :]  # central difference along i (x)
  gx = d_i[..., :-2] + 2 * d_i[..., 1:-1] + d_i[..., 2:]
  d_j = h[..., :, 2:] - h[..., :, :-2]  # along j (y)
  gy = d_j[..., :-2, :] + 2 * d_j[..., 1:-1, :] + d_j[..., 2:, :]
  return gx / (8.0 * spacing), gy / (8.0 * spacing)


def sobel_xy(h: torch.Tensor, resolution: float = RESOLUTION) -> tuple[torch.Tensor, torch.Tensor]:
  """Sobel derivatives of [B, NX, NY] maps with replicated borders (m/m), each [B, NX, NY]."""
  return sobel_interior(F.pad(h[:, None], (1, 1, 1, 1), mode="replicate")[:, 0], resolution)


def magnitude(gx: torch.Tensor, gy: torch.Tensor) -> torch.Tensor:
  """||(gx, gy)||_2; exact 0 with a zero (not NaN) gradient where the gradient vanishes."""
  sq = gx * gx + gy * gy
  pos = sq > 0
  return torch.where(pos, torch.sqrt(torch.where(pos, sq, torch.ones_like(sq))), torch.zeros_like(sq))


def exceeds(gx: torch.Tensor, gy: torch.Tensor, threshold: float) -> torch.Tensor:
  """Where the Sobel magnitude exceeds ``threshold``, bool [...].

  Compares squares, ``gx * gx + gy * gy > threshold ** 2`` (the squared threshold taken in float64, then
  in the gradient's dtype), not ``sqrt(gx * gx + gy * gy) > threshold``: a multiply and an add are
  correctly rounded IEEE operations and give the same bits on every CPU, while torch's CPU ``sqrt`` is
  not correctly rounded on every instruction set (torch 2.13 on an AVX2 AMD EPYC gives 0.41999999 for
  sqrt(0.1764f), whose correctly rounded root is 0.42000002), so a magnitude at the threshold could be
  above it on one CPU and not on another.
  """
  return gx * gx + gy * gy > threshold * threshold


def below(gx: torch.Tensor, gy: torch.Tensor, threshold: float) -> torch.Tensor:
  """Where the Sobel magnitude is below ``threshold``, bool [...] (squares compared, as :func:`exceeds`)."""
  return gx * gx + gy * gy < threshold * threshold
