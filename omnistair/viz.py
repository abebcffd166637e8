"""Figures (matplotlib, Agg): local maps, robot pose on the terrain, confidence-coloured clouds.

Every figure can carry PNG text metadata (``metadata``): :func:`model_metadata` names the
reconstruction model that made it and its SHA-256, so a figure in the docs can be checked against
the shipped file (``make figures`` regenerates them).
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from omnistair.grid import GRID  # noqa: E402
from omnistair.terrain.heights import height_at  # noqa: E402

_EXTENT = (GRID.y_max, GRID.y_min, GRID.x_min, GRID.x_max)  # left on the left, forward up

MODEL_KEY = "omnistair:model"
MODEL_SHA256_KEY = "omnistair:model_sha256"
MACHINE_KEY = "omnistair:machine"


def file_sha256(path: str | Path) -> str:
  """Hex SHA-256 of a file's bytes."""
  h = hashlib.sha256()
  with open(path, "rb") as f:
    for block in iter(lambda: f.read(1 << 20), b""):
      h.update(block)
  return h.hexdigest()


def stamp_png(path: str | Path, metadata: dict[str, str]) -> None:
  """Add text metadata to a PNG that its writer saved without (same pixels and dpi; keys kept)."""
  from PIL import Image, PngImagePlugin

  with Image.open(path) as im:
    im.load()
    info = PngImagePlugin.PngInfo()
    for k, v in {**im.text, **metadata}.items():
      info.add_text(k, v)
    kw = {"dpi": im.info["dpi"]} if "dpi" in im.info else {}
    im.save(path, format="PNG", pnginfo=info, **kw)


def model_metadata(model_path: str | Path | None) -> dict[str, str]:
  """PNG text metadata naming the reconstruction model of a figure (file name and SHA-256), or
  'none' for both when no model ran."""
  if model_path is None:
    return {MODEL_KEY: "none", MODEL_SHA256_KEY: "none"}
  return {MODEL_KEY: Path(model_path).name, MODEL_SHA256_KEY: file_sha256(model_path)}


def _map_axes(ax, img, title, vmin, vmax, cmap="viridis"):
  im = ax.imshow(img, origin="lower", extent=_EXTENT, vmin=vmin, vmax=vmax, cmap=cmap, interpolation="nearest")
  ax.set_title(title, fontsize=9)
  ax.set_xlabel("y (m, left)")
  ax.set_ylabel("x (m, forward)")
  return im


def phase_figure(path: Path, title: str, spec, step, recon: np.ndarray | None = None,
                 cloud: np.ndarray | None = None, cloud_conf: np.ndarray | None = None,
                 protect_radius: float = 0.75, metadata: dict[str, str] | None = None) -> None:
  """One frame of a phase: ground truth, raw sparse map, invalid mask, [reconstruction], pose, cloud."""
  from matplotlib.patches import Patch

  gt, lm = step.gt, step.local
  vmin, vmax = float(gt.min()) - 0.05, float(gt.max()) + 0.05
  ncols = 6 if recon is not None else 5
  fig, axes = plt.subplots(1, ncols, figsize=(3.9 * ncols, 4.4))
  fig.subplots_adjust(wspace=0.5)
  _map_axes(axes[0], gt, "ground truth (m)", vmin, vmax)
  raw = np.where(lm.invalid, np.nan, lm.height)
  im = _map_axes(axes[1], raw, f"raw sparse map, coverage {lm.coverage:.0%}", vmin, vmax)
  _map_axes(axes[2], lm.invalid.astype(float), "invalid mask", 0, 1, cmap="gray_r")
  axes[2].legend(handles=[Patch(facecolor="black", label="invalid (unmeasured)"),
                          Patch(facecolor="white", edgecolor="gray", label="valid")],
                 fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, frameon=False)
  k = 3
  if recon is not None:
    _map_axes(axes[3], recon, "EGAU reconstruction (m)", vmin, vmax)
    k = 4
  fig.colorbar(im, ax=axes[:k], shrink=0.7, label="height above foot frame (m)")
  _pose_axes(axes[k], spec, step)
  _cloud_axes(axes[k + 1], step, cloud, cloud_conf, protect_radius)
  fig.suptitle(f"{title}: one frame, t = {step.t:.1f} s (the demo's table pools every frame of the phase)")
  fig.savefig(path, dpi=90, bbox_inches="tight", metadata=metadata)
  plt.close(fig)


def _pose_axes(ax, spec, step, half: float = 2.5) -> None:
  f = step.frame_true
  xs = np.linspace(f.x - half, f.x + half, 200)
  ys = np.linspace(f.y - half, f.y + half, 200)
  xx, yy = np.meshgrid(xs, ys, indexing="xy")
  ax.imshow(height_at(spec, xx, yy), origin="lower", extent=(xs[0], xs[-1], ys[0], ys[-1]), cmap="terrain")
  corners = np.array([[GRID.x_min, GRID.y_min], [GRID.x_max, GRID.y_min], [GRID.x_max, GRID.y_max],
                      [GRID.x_min, GRID.y_max], [GRID.x_min, GRID.y_min]])
  w = f.to_world_xy(corners)
  ax.plot(w[:, 0], w[:, 1], "r-", lw=1.2, label="28x20 map")
  ax.arrow(f.x, f.y, 0.4 * math.cos(f.yaw), 0.4 * math.sin(f.yaw), width=0.03, color="k")
  ax.set_title("robot pose (world, terrain height)", fontsize=9)
  ax.set_xlabel("x (m)")
  ax.set_ylabel("y (m)")
  ax.legend(fontsize=7, loc="lower left")


def _cloud_axes(ax, step, cloud, conf, protect_radius) -> None:
  ax.set_title("rolling map, colour = confidence (side view)", fontsize=9)
  if cloud is None or cloud.shape[0] == 0:
    return
  f = step.frame_est
  c, s = math.cos(f.yaw), math.sin(f.yaw)
  lx = c * (cloud[:, 0] - f.x) + s * (cloud[:, 1] - f.y)
  sc = ax.scatter(lx, cloud[:, 2] - f.z, c=conf, s=1, cmap="inferno", vmin=0, vmax=1)
  ax.axvspan(-protect_radius, protect_radius, color="tab:blue", alpha=0.1, label="protection zone")
  ax.set_xlabel("x forward (m)")
  ax.set_ylabel("z above foot frame (m)")
  ax.legend(fontsize=7, loc="upper left")
  plt.colorbar(sc, ax=ax, shrink=0.7)


def timeline_figure(path: Path, t: np.ndarray, series: dict[str, np.ndarray], latency: dict[str, np.ndarray],
                    phases: list[tuple[float, str]], machine: str | None = None,
                    metadata: dict[str, str] | None = None) -> None:
  """Coverage (top) and per-step latency (bottom) over time with phase boundaries; legends outside
  the axes, ``machine`` (where the latencies were measured) in the latency panel's title."""
  fig, (a, b) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
  for name, v in series.items():
    a.plot(t, v, label=name)
  a.set_ylabel("coverage of the 28x20 map")
  a.set_ylim(0, 1.02)
  for name, v in latency.items():
    v = np.asarray(v, float)
    ok = np.isfinite(v) & (v > 0)
    b.plot(t[ok], v[ok], ".", ms=2, label=name)
  b.set_ylabel("latency (ms)")
  b.set_yscale("log")
  b.set_xlabel("time (s)")
  b.set_title("per-step latency" + (f", {machine}" if machine else ""), fontsize=9)
  for ax in (a, b):
    for t0, name in phases:
      ax.axvline(t0, color="gray", lw=0.6)
      if ax is a:
        ax.text(t0 + 0.1, 0.03, name, fontsize=7, rotation=90)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, markerscale=4)
  fig.savefig(path, dpi=90, bbox_inches="tight", metadata=metadata)
  plt.close(fig)


def safe_stepping_figure(path: Path, tables: dict[str, dict], directions) -> None:
  """Fig. 5 (a): safe stepping rate (%) against riser height per direction, ascent and descent.

  ``tables`` maps a curve label (a map source, a policy) to its ``{"<direction>_<ascent|descent>":
  [{"height", "safe_rate"}, ...]}`` table; cases with no footstep (``safe_rate`` None) are left out.
  """
  fig, axes = plt.subplots(2, 3, figsize=(12, 6), sharey=True)
  for ci, kind in enumerate(("ascent", "descent")):
    for di, d in enumerate(directions):
      ax = axes[ci, di]
      for label, table in tables.items():
        rows = [r for r in table[f"{d}_{kind}"] if r["safe_rate"] is not None]
        ax.plot([r["height"] for r in rows], [100 * r["safe_rate"] for r in rows], "o-", label=label)
      ax.set_title(f"{d} {kind}")
      ax.set_ylim(0, 105)
      ax.set_xlabel("riser height (m)")
      if di == 0:
        ax.set_ylabel("safe stepping rate (%)")
  axes[0, 0].legend()
  fig.tight_layout()
  fig.savefig(path, dpi=100)
  plt.close(fig)

