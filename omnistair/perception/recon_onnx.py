"""Onboard reconstruction runtime: an exported EGAU/baseline ONNX file run with onnxruntime (no torch).

The ONNX file (``omnistair recon export``) has inputs ``sparse_height`` float32 [B, 28, 20] (metres in the
foot frame, 0 in invalid cells) and ``invalid`` bool [B, 28, 20], then ``cell_offset`` float32
[B, 28, 20, 2] (``LocalMap.info["cell_offset"]``) when the network takes it (``net_config.max_cell_offset``
set, as in the shipped ``egau.onnx``), and outputs ``height`` float32 [B, 28, 20] (metres) and
``edge_prob`` float32 [B, 28, 20]. Its metadata records the grid
convention, the omnistair version, the normalisation and the network config; the runner refuses a
file whose grid differs from :data:`omnistair.grid.GRID`.

Providers: CUDA when onnxruntime offers it, else CPU (``providers`` overrides). ``num_threads``
sets onnxruntime's intra-op threads (0: onnxruntime's default, all cores).

:meth:`ReconRunner.run` is the bare network; :meth:`ReconRunner.reconstruct` and
:meth:`ReconRunner.run_guarded` put the guardrails of :mod:`omnistair.perception.guardrails` around it
(outlier cells rejected, the output bounded at measured cells, the raw map below a coverage threshold),
on by default (``guardrails`` of the runner or of the call; ``GuardrailCfg(enabled=False)`` turns them off).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from omnistair.errors import InputFileError
from omnistair.grid import GRID
from omnistair.perception.guardrails import Guarded, GuardrailCfg, guarded_reconstruction
from omnistair.perception.local_map import CELL_ARRAY_SHAPES, CELL_ARRAYS, LocalMap, network_cell_inputs
from omnistair.perception.onnx_session import default_providers, onnx_session
from omnistair.perception.rolling_map import RollingMapCfg

ONNX_FORMAT = "omnistair-recon-onnx/1"
ASSETS = Path(__file__).resolve().parents[1] / "assets"
SHIPPED_MODEL = ASSETS / "egau.onnx"
SHIPPED_LIGHT_MODEL = ASSETS / "egau_light.onnx"
SHIPPED_INT8_MODEL = ASSETS / "egau_int8.onnx"
"""The shipped EGAU quantized to int8 (``omnistair recon quantize``), when present."""
INPUT_NAMES = ("sparse_height", "invalid")
OUTPUT_NAMES = ("height", "edge_prob")


class ReconModelError(InputFileError):
  """The ONNX file is missing, corrupt or not an omnistair reconstruction model."""


class ReconInputError(InputFileError):
  """An input map or mask has the wrong shape or dtype, contains NaN/inf, or is missing."""


@dataclass(frozen=True)
class Reconstruction:
  height: np.ndarray  # float32 [NX, NY] or [B, NX, NY], metres
  edge_prob: np.ndarray  # float32, same shape


class ReconRunner:
  """Runs a reconstruction ONNX file on 28 x 20 maps."""

  def __init__(self, path: str | Path | None = None, num_threads: int = 0, providers: list[str] | None = None,
               profile_prefix: str | None = None, guardrails: GuardrailCfg = GuardrailCfg()):
    self.guardrails = guardrails
    """The guardrails :meth:`reconstruct` applies unless its call gives others."""
    self.path = Path(path) if path is not None else SHIPPED_MODEL
    if not self.path.exists():
      hint = " (the shipped model; train and export one with `omnistair recon train` / `recon export`)" \
        if path is None else ""
      raise ReconModelError(f"reconstruction model not found: {self.path}{hint}")
    # profile_prefix: onnxruntime's per-node profile (perception.recon_profile)
    self.session = onnx_session(self.path, num_threads, providers or default_providers(), ReconModelError,
                                profile_prefix)
    meta = self.session.get_modelmeta().custom_metadata_map
    if meta.get("omnistair.format") != ONNX_FORMAT:
      raise ReconModelError(f"{self.path}: not an omnistair reconstruction model "
                            f"(metadata omnistair.format={meta.get('omnistair.format')!r}, want {ONNX_FORMAT!r})")
    grid = json.loads(meta.get("omnistair.grid", "{}"))
    want = {"nx": GRID.nx, "ny": GRID.ny, "resolution": GRID.resolution, "x_min": GRID.x_min, "y_min": GRID.y_min}
    if grid != want:
      raise ReconModelError(f"{self.path}: model grid {grid} differs from omnistair.grid.GRID {want}")
    try:
      net = json.loads(meta.get("omnistair.net_config", "{}"))
      cells = network_cell_inputs(net.get("max_cell_offset"))
      unknown = [*net.get("cell_inputs", ())] + (["ray_ceiling"] if net.get("ceiling_margin") is not None else [])
    except (json.JSONDecodeError, TypeError, AttributeError) as e:
      raise ReconModelError(f"{self.path}: malformed omnistair.net_config metadata ({e})") from e
    if unknown:
      raise ReconModelError(f"{self.path}: takes the cell inputs {unknown}, which the rolling map does not give "
                            f"(it gives {list(CELL_ARRAY_SHAPES)})")
    self.cell_inputs = cells
    """The per-cell inputs the model takes besides map and mask (names of ``LocalMap.info`` arrays)."""
    ins = [i.name for i in self.session.get_inputs()]
    outs = [o.name for o in self.session.get_outputs()]
    want_in = list(INPUT_NAMES + cells)
    if ins != want_in or tuple(outs) != OUTPUT_NAMES:
      raise ReconModelError(f"{self.path}: inputs {ins} / outputs {outs}, want {want_in} / {list(OUTPUT_NAMES)}")
    self.metadata = dict(meta)
    self.providers = self.session.get_providers()

  @property
  def params(self) -> int:
    return int(self.metadata.get("omnistair.params", "0"))

  @staticmethod
  def _check(height, invalid) -> tuple[np.ndarray, np.ndarray, bool]:
    if invalid is None:
      raise ReconInputError("the invalid mask is missing: pass a bool [28, 20] mask (True = no measurement)")
    if height is None:
      raise ReconInputError("the height map is missing")
    h = np.asarray(height)
    m = np.asarray(invalid)
    shape = GRID.shape
    if h.shape[-2:] != shape or h.ndim not in (2, 3):
      raise ReconInputError(f"height map must be [{shape[0]}, {shape[1]}] or [B, {shape[0]}, {shape[1]}], "
                            f"got {list(h.shape)}")
    if m.shape != h.shape:
      raise ReconInputError(f"invalid mask shape {list(m.shape)} != height map shape {list(h.shape)}")
    if h.dtype not in (np.float32, np.float64):
      raise ReconInputError(f"height map dtype must be float32 (or float64), got {h.dtype}")
    if m.dtype != np.bool_:
      raise ReconInputError(f"invalid mask dtype must be bool, got {m.dtype}")
    bad = ~np.isfinite(h)
    if bad.any():
      raise ReconInputError(f"height map contains {int(bad.sum())} NaN/inf cells; invalid cells must hold 0 "
                            "and be marked in the mask")
    single = h.ndim == 2
    h32 = np.ascontiguousarray(h, dtype=np.float32)
    m = np.ascontiguousarray(m)
    return (h32[None], m[None], True) if single else (h32, m, False)

  @staticmethod
  def _check_cell_input(name: str, x, map_shape: tuple[int, ...]) -> np.ndarray:
    if x is None:
      raise ReconInputError(f"this model takes the cell input {name!r} (LocalMap.info[{name!r}] of the rolling "
                            "map); none was given")
    a = np.asarray(x)
    want = map_shape + CELL_ARRAY_SHAPES[name]
    if a.shape != want:
      raise ReconInputError(f"cell input {name!r} must be {list(want)} (the map's shape + "
                            f"{list(CELL_ARRAY_SHAPES[name])}), got {list(a.shape)}")
    if a.dtype not in (np.float32, np.float64):
      raise ReconInputError(f"cell input {name!r} dtype must be float32 (or float64), got {a.dtype}")
    bad = ~np.isfinite(a)
    if bad.any():
      raise ReconInputError(f"cell input {name!r} contains {int(bad.sum())} NaN/inf values; "
                            f"{CELL_ARRAYS[name].unmeasured}")
    a = np.ascontiguousarray(a, dtype=np.float32)
    return a[None] if len(map_shape) == 2 else a

  def _network(self, h: np.ndarray, m: np.ndarray, cells: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The session on checked batches [B, NX, NY] and checked cell inputs (those the model takes are used)."""
    feeds = {"sparse_height": h, "invalid": m, **{n: cells[n] for n in self.cell_inputs}}
    out_h, out_e = self.session.run(None, feeds)
    return out_h, out_e

  def _checked_cells(self, cell_inputs: dict | None, map_shape: tuple[int, ...], extra: tuple[str, ...] = ()) -> dict:
    """The cell inputs the model takes (required) and those of ``extra`` that are given, checked, batched."""
    given = cell_inputs or {}
    names = list(self.cell_inputs) + [n for n in extra if n not in self.cell_inputs and given.get(n) is not None]
    return {n: self._check_cell_input(n, given.get(n), map_shape) for n in names}

  def run(self, height: np.ndarray, invalid: np.ndarray,
          cell_inputs: dict[str, np.ndarray] | None = None) -> Reconstruction:
    """Reconstruct one map [NX, NY] or a batch [B, NX, NY]; ``cell_inputs`` by name, shaped like the map
    (+ ``CELL_ARRAY_SHAPES[name]``), are needed for the ones the model takes (:attr:`cell_inputs`) and
    ignored otherwise. The bare network, no guardrails."""
    h, m, single = self._check(height, invalid)
    out_h, out_e = self._network(h, m, self._checked_cells(cell_inputs, np.shape(height)))
    return Reconstruction(out_h[0], out_e[0]) if single else Reconstruction(out_h, out_e)

  def run_guarded(self, height: np.ndarray, invalid: np.ndarray, cell_inputs: dict[str, np.ndarray] | None = None,
                  guardrails: GuardrailCfg | None = None) -> Guarded:
    """The network inside the guardrails (``guardrails``, default :attr:`guardrails`) on one map [NX, NY]
    or a batch [B, NX, NY], always returned batched [B, ...]; ``cell_inputs`` as in :meth:`run`, and
    ``cell_offset``, when given, also sets the bound of each measured cell."""
    h, m, _ = self._check(height, invalid)
    cells = self._checked_cells(cell_inputs, np.shape(height), extra=("cell_offset",))
    return guarded_reconstruction(self._network, h, m, cells, self.guardrails if guardrails is None else guardrails)

  def reconstruct(self, local_map: LocalMap, guardrails: GuardrailCfg | None = None) -> tuple[LocalMap, np.ndarray]:
    """(map, edge probability [NX, NY]) of a raw local map (its ``info`` supplies the cell inputs the model
    takes) through the guardrails (``guardrails``, default :attr:`guardrails`). The map is dense (no
    invalid cell), or, where the coverage fallback applies, the raw map (outlier cells removed, 0 in
    unmeasured cells) with its mask and an all-zero edge probability. ``info["guardrails"]`` says what
    the guardrails did (:data:`omnistair.perception.guardrails.REPORT_KEYS`), ``info["reconstructed"]``
    whether the network's output is returned."""
    cfg = self.guardrails if guardrails is None else guardrails
    g = self.run_guarded(local_map.height, local_map.invalid, local_map.info, cfg)
    report = g.report(0, cfg.enabled)
    info = dict(local_map.info, reconstructed=not report["fallback"], model=self.path.name, guardrails=report)
    return LocalMap(g.height[0], g.invalid[0], local_map.t, info), g.edge_prob[0]


def rolling_map_cfg(runner: ReconRunner | None, cfg: RollingMapCfg = RollingMapCfg()) -> RollingMapCfg:
  """The rolling-map config for a pipeline that feeds ``runner``: ``cfg`` as it is, with or without one
  (every rolling map gives ``cell_offset``, the one cell input a model takes)."""
  return cfg
