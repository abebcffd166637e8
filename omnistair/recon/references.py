"""Classical references of Table II's comparison: the raw map and OpenCV Telea inpainting."""

from __future__ import annotations

import numpy as np

from omnistair.perception.metrics import map_metrics

TELEA_STEP = 1e-4
"""Quantisation step (m) of the 16-bit image handed to cv2.inpaint."""


def raw_metrics(raw: np.ndarray, invalid: np.ndarray, gt: np.ndarray) -> dict[str, float]:
  """Metrics of the unfilled map on its valid cells only (coverage < 1)."""
  return map_metrics(raw, gt, valid=~np.asarray(invalid, bool))


def telea_inpaint(raw: np.ndarray, invalid: np.ndarray, radius: float = 3.0) -> np.ndarray:
  """Fill invalid cells with cv2.inpaint (Telea), per frame; [N, NX, NY] or [NX, NY] float32.

  A frame without any valid cell stays 0 (nothing to propagate). OpenCV 5.1's 32-bit float Telea
  path returns garbage on these maps, so heights are quantised to 16-bit steps of
  ``TELEA_STEP`` (0.1 mm) above the frame's lowest valid cell, inpainted, and scaled back.
  """
  import cv2

  raw = np.asarray(raw, np.float32)
  invalid = np.asarray(invalid, bool)
  single = raw.ndim == 2
  r, m = (raw[None], invalid[None]) if single else (raw, invalid)
  out = np.empty_like(r)
  for k in range(len(r)):
    if m[k].all() or not m[k].any():
      out[k] = np.where(m[k], 0.0, r[k])
      continue
    lo = float(r[k][~m[k]].min())
    q = np.clip(np.round((r[k] - lo) / TELEA_STEP), 0, 65535)
    q = np.where(m[k], 0, q).astype(np.uint16)
    filled = cv2.inpaint(q, m[k].astype(np.uint8), float(radius), cv2.INPAINT_TELEA)
    out[k] = np.where(m[k], lo + filled.astype(np.float64) * TELEA_STEP, r[k])
  return out[0] if single else out
