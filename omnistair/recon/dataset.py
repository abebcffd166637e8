"""Reconstruction datasets on disk (numpy only; no torch).

Layout of a dataset directory::

  DIR/meta.json                 seed, frame counts, terrains (seed, family, level, split, spec), shards
  DIR/<split>/shard_00000.npz   raw, invalid, gt, edge, terrain, t (one row per frame)

* ``raw`` float32 [N, NX, NY]: sparse rolling-map heights in the foot frame, 0 in invalid cells;
* ``invalid`` bool [N, NX, NY]; ``gt`` float32 [N, NX, NY]: ground truth in the same frame;
* ``edge`` bool [N, NX, NY]: ``M_edge`` of ``gt`` (metrics.EDGE_THRESHOLD);
* ``terrain`` int32 [N]: index into ``meta["terrains"]``; ``t`` float32 [N]: frame time (s);
* ``cell_offset`` float32 [N, NX, NY, 2], optional (the pipeline source writes it, the synthetic one
  does not): the xy centroid of the returns the statistic chose, relative to the cell centre, in cells
  (``LocalMap.info["cell_offset"]``), 0 in invalid cells.

A split has an optional array only if every shard has it; other arrays a shard holds are not read.

Splits are by terrain: every terrain (one terrain seed, one motion seed) belongs to exactly one
of ``train``, ``val``, ``test``; ``heldout`` holds terrain families never used in training (narrow
0.20 m treads with 0.18-0.23 m risers). Shard files are written with fixed zip timestamps, so the
same seed and arguments give byte-identical files.
"""

from __future__ import annotations

import io
import json
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from omnistair.errors import InputFileError
from omnistair.grid import GRID
from omnistair.perception.local_map import CELL_ARRAY_SHAPES

SPLITS = ("train", "val", "test", "heldout")
ARRAY_FIELDS = ("raw", "invalid", "gt", "edge", "terrain", "t")
OPTIONAL_FIELDS = tuple(CELL_ARRAY_SHAPES)
"""The optional per-cell arrays, shaped [N, NX, NY] + ``CELL_ARRAY_SHAPES[name]``."""
FORMAT_VERSION = 1


class DatasetError(InputFileError):
  """A dataset directory or shard is missing or malformed; the message names the file."""


@dataclass
class FrameArrays:
  """Frames of one split, stacked."""

  raw: np.ndarray
  invalid: np.ndarray
  gt: np.ndarray
  edge: np.ndarray
  terrain: np.ndarray
  t: np.ndarray
  cell_offset: np.ndarray | None = None

  def __len__(self) -> int:
    return int(self.raw.shape[0])

  def _optional(self, fn) -> dict:
    return {f: fn(getattr(self, f)) for f in OPTIONAL_FIELDS if getattr(self, f) is not None}

  def cell_inputs(self) -> dict[str, np.ndarray]:
    """The optional per-cell arrays present, by name (what a network's ``cell_inputs`` draw on)."""
    return self._optional(lambda a: a)

  def subset(self, idx: np.ndarray) -> "FrameArrays":
    return FrameArrays(*(getattr(self, f)[idx] for f in ARRAY_FIELDS), **self._optional(lambda a: a[idx]))

  @staticmethod
  def concat(parts: list["FrameArrays"]) -> "FrameArrays":
    """Frames of all parts in order; an optional field is kept only if every part has it."""
    if not parts:
      return FrameArrays.empty()
    opt = {f: np.concatenate([getattr(p, f) for p in parts]) for f in OPTIONAL_FIELDS
           if all(getattr(p, f) is not None for p in parts)}
    return FrameArrays(*(np.concatenate([getattr(p, f) for p in parts]) for f in ARRAY_FIELDS), **opt)

  @staticmethod
  def empty() -> "FrameArrays":
    s = (0,) + GRID.shape
    return FrameArrays(np.zeros(s, np.float32), np.zeros(s, bool), np.zeros(s, np.float32), np.zeros(s, bool),
                       np.zeros(0, np.int32), np.zeros(0, np.float32))


def write_npz_deterministic(path: Path, arrays: dict[str, np.ndarray]) -> None:
  """np.savez_compressed with fixed zip timestamps (byte-identical for identical arrays)."""
  path.parent.mkdir(parents=True, exist_ok=True)
  tmp = path.with_suffix(".tmp")
  with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
    for name in sorted(arrays):
      buf = io.BytesIO()
      np.lib.format.write_array(buf, np.ascontiguousarray(arrays[name]), allow_pickle=False)
      info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
      info.compress_type = zipfile.ZIP_DEFLATED
      zf.writestr(info, buf.getvalue())
  tmp.replace(path)


def write_shard(path: Path, frames: FrameArrays) -> None:
  write_npz_deterministic(path, {**{f: getattr(frames, f) for f in ARRAY_FIELDS}, **frames.cell_inputs()})


def read_shard(path: Path, cell_inputs: tuple[str, ...] | None = None) -> FrameArrays:
  """A shard's frames, with the optional arrays named in ``cell_inputs`` (default: all it has)."""
  wanted = OPTIONAL_FIELDS if cell_inputs is None else tuple(cell_inputs)
  try:
    with np.load(path, allow_pickle=False) as z:
      missing = [f for f in ARRAY_FIELDS if f not in z.files]
      if missing:
        raise DatasetError(f"{path}: shard lacks arrays {missing}")
      fr = FrameArrays(*(z[f] for f in ARRAY_FIELDS),
                       **{f: z[f] for f in OPTIONAL_FIELDS if f in z.files and f in wanted})
  except (OSError, zipfile.BadZipFile, ValueError) as e:
    if isinstance(e, DatasetError):
      raise
    raise DatasetError(f"{path}: not a readable shard ({e})") from e
  if fr.raw.shape[1:] != GRID.shape or fr.gt.shape != fr.raw.shape or fr.invalid.shape != fr.raw.shape:
    raise DatasetError(f"{path}: arrays must be [N, {GRID.nx}, {GRID.ny}], got raw {fr.raw.shape}")
  for f, a in fr.cell_inputs().items():
    want = fr.raw.shape + CELL_ARRAY_SHAPES[f]
    if a.shape != want:
      raise DatasetError(f"{path}: {f} must have shape {want}, got {a.shape}")
  return fr


def read_meta(data_dir: str | Path) -> dict:
  p = Path(data_dir) / "meta.json"
  if not p.exists():
    raise DatasetError(f"{p}: no dataset here (run `omnistair data generate --out {data_dir}`)")
  try:
    return json.loads(p.read_text())
  except json.JSONDecodeError as e:
    raise DatasetError(f"{p}: malformed meta.json ({e})") from e


def load_split(data_dir: str | Path, split: str, max_frames: int | None = None,
               cell_inputs: tuple[str, ...] | None = None) -> FrameArrays:
  """All frames of a split (in shard order), optionally only the first ``max_frames``, with the optional
  arrays named in ``cell_inputs`` (default: all the shards have)."""
  if split not in SPLITS:
    raise DatasetError(f"split must be one of {SPLITS}, got {split!r}")
  meta = read_meta(data_dir)
  parts, n = [], 0
  for rel in meta["splits"].get(split, {}).get("shards", []):
    fr = read_shard(Path(data_dir) / rel, cell_inputs)
    parts.append(fr)
    n += len(fr)
    if max_frames is not None and n >= max_frames:
      break
  out = FrameArrays.concat(parts)
  return out.subset(np.arange(min(len(out), max_frames))) if max_frames is not None else out


def dataset_dirs(data: str | Path) -> list[str]:
  """The directories of a comma-separated dataset list ("a,b" -> ["a", "b"]; blanks dropped)."""
  return [d.strip() for d in str(data).split(",") if d.strip()]


def load_splits(data: str | Path, split: str, max_frames: int | None = None,
                cell_inputs: tuple[str, ...] | None = None) -> FrameArrays:
  """Frames of a split from one dataset or several, given as comma-separated directories (their
  frames concatenated in that order; ``max_frames`` is shared evenly). ``terrain`` indices then refer
  to each frame's own dataset, so use this for training, not for per-family scoring. ``cell_inputs``:
  as :func:`load_split`."""
  dirs = dataset_dirs(data)
  if not dirs:
    raise DatasetError("no dataset directory given")
  each = None if max_frames is None else -(-max_frames // len(dirs))  # ceil
  out = FrameArrays.concat([load_split(d, split, each, cell_inputs) for d in dirs])
  return out if max_frames is None or len(out) <= max_frames else out.subset(np.arange(max_frames))


def terrain_families(meta: dict, frames: FrameArrays) -> np.ndarray:
  """Family name of every frame (from ``meta["terrains"]``)."""
  fam = np.array([t["family"] for t in meta["terrains"]])
  return fam[frames.terrain]
