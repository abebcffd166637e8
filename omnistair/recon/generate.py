"""Dataset generation: curriculum terrains x random omnidirectional motion through a frame source.

The frame source of ``omnistair data generate`` is the real simulation,
``omnistair.sim.pipeline.generate_frames`` (Mid-360 ray casting with self-occlusion,
gradient-conditioned ray drop, odometry drift, the runtime rolling map and extraction).
:func:`synthetic_frames` is a *synthetic stand-in* (exact heights plus random and structured
holes, no LiDAR) used by the tests only; a dataset records its source in ``meta.json``.

Terrain k of a dataset draws everything from ``numpy.random.default_rng([seed, k])``: its family,
curriculum level, terrain parameters and the motion seed passed to the frame source. Terrain k
goes to ``train`` if ``k % 10 < 8``, ``val`` if ``k % 10 == 8`` and ``test`` if ``k % 10 == 9``;
the ``heldout`` terrains (narrow 0.20 m treads, 0.18-0.23 m risers) come after them.

With ``structures`` (off by default, so the recipes of the existing datasets are unchanged),
every curriculum and held-out terrain also gets random see-through treads and structures
(:func:`omnistair.terrain.structures.add_structures`: ceilings, door frames, tables, handrails,
overhead flights), drawn from a separate generator ``default_rng([seed, k, STRUCTURE_STREAM])``:
the terrain's other draws, its motion seed and its ground truth are those of the same dataset
without structures.
"""

from __future__ import annotations

import importlib
import math
import multiprocessing as mp
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Iterator

import json
import numpy as np

from omnistair.grid import GRID
from omnistair.perception.metrics import edge_flat_masks
from omnistair.recon.dataset import FORMAT_VERSION, OPTIONAL_FIELDS, SPLITS, FrameArrays, write_shard
from omnistair.terrain.curriculum import (FAMILIES, NUM_LEVELS, CurriculumTerrainCfg, make_stairs,
                                          riser_for_level, sample_terrain)
from omnistair.terrain.heights import height_at
from omnistair.terrain.spec import Box, TerrainSpec
from omnistair.terrain.spec_file import load_terrain, terrain_to_dict
from omnistair.terrain.structures import STRUCTURE_PROBABILITIES, add_structures

STRUCTURE_STREAM = 2
"""Third seed word of the generator that draws a terrain's structures."""

TRAIN_FAMILIES = ("stairs_up", "stairs_down", "slope_up", "slope_down", "flat", "mixed")
TRAIN_FAMILY_WEIGHTS = (0.25, 0.25, 0.1, 0.1, 0.1, 0.2)
HELDOUT_FAMILIES = ("narrow_stairs_up", "narrow_stairs_down")
HELDOUT_TREAD = 0.20
HELDOUT_RISER_RANGE = (0.18, 0.23)

SOURCES = {
  "pipeline": "omnistair.sim.pipeline:generate_frames",
  "synthetic": "omnistair.recon.generate:synthetic_frames",
}


STEADY_STATE_WARMUP = 8.0
"""Default walk-in length (s): long enough that the map is in the steady state of a walking robot."""


@dataclass(frozen=True)
class GenerateConfig:
  out: str
  frames: int = 20000
  """Frames of the train + val + test splits together."""
  seed: int = 0
  frames_per_terrain: int = 50
  heldout_frames: int | None = None
  """Frames of the held-out families (default: 10 % of ``frames``; 0 to skip)."""
  terrain_spec: str | None = None
  """A terrain spec file to use for every terrain instead of the curriculum."""
  shard_frames: int = 2000
  workers: int = 2
  source: str = "pipeline"
  randomize_motion: bool = True
  cell_statistic: str | None = None
  """Rolling-map cell statistic of the pipeline source (None: the ``RollingMapCfg`` default); the
  resolved name is recorded in meta.json."""
  walk_in: bool = True
  """Pipeline source: the warm-up (``warmup``) is a walk into the spawn pose, so frames show a map in
  steady state (``sim.pipeline.generate_frames``); False gives cold starts (the robot appears at
  the spawn pose with an empty map)."""
  warmup: float | None = None
  """Pipeline source: seconds simulated before the first recorded frame; with ``walk_in`` the
  length of the walk. None: 8 s with a walk-in, the steady state of a robot that has been walking
  (on ``recon_w8``'s test split 0.99 of the cells are measured), and 2.5 s for a cold start. A 2.5 s
  walk-in, as in ``recon_w1``, leaves about a third of the map unseen: the part behind the walk's
  start, which the head-mounted Mid-360 never had in view."""
  noiseless: bool = False
  """Pipeline source: no range noise and a perfect pose (``sim.pipeline.noiseless_sensing``; ray drop
  and occlusion kept), to measure what the rasterization and the sensor's view alone leave."""
  structures: bool = False
  """Add random see-through treads and structures (ceilings, door frames, tables, handrails, overhead
  flights) to every curriculum and held-out terrain, with ``STRUCTURE_PROBABILITIES`` (recorded in
  meta.json); False keeps the recipe of the datasets made before they existed."""
  splits: tuple[str, ...] | None = None
  """Generate only the terrains of these splits (None: all). The plan is unchanged, so e.g. the test
  split alone holds the same terrains, routes and frames as the test split of the full dataset;
  meta.json lists every planned terrain, and its split counts say which were generated."""

  def __post_init__(self):
    self.resolved_warmup()  # validates
    if self.splits is not None and (not self.splits or set(self.splits) - set(SPLITS)):
      raise ValueError(f"splits must be a non-empty subset of {','.join(SPLITS)}; got {self.splits!r}")
    if self.noiseless and self.source != "pipeline":
      raise ValueError(f"noiseless needs the pipeline source (the {self.source} source has no sensor)")

  def resolved_warmup(self) -> float:
    """The warm-up in seconds: ``warmup``, else :data:`STEADY_STATE_WARMUP` with a walk-in and the
    pipeline's default (2.5 s) for a cold start."""
    from omnistair.sim.pipeline import DEFAULT_WARMUP

    w = self.warmup if self.warmup is not None else (STEADY_STATE_WARMUP if self.walk_in else DEFAULT_WARMUP)
    if not (math.isfinite(w) and w > 0):
      raise ValueError(f"warmup must be a positive number of seconds, got {w}")
    return float(w)

  def resolved_cell_statistic(self) -> str | None:
    """The statistic the pipeline source uses (None for the synthetic source, which has no map)."""
    from omnistair.perception.rolling_map import RollingMapCfg

    if self.source != "pipeline":
      return None
    return RollingMapCfg(cell_statistic=self.cell_statistic or RollingMapCfg.cell_statistic).cell_statistic  # validates


@dataclass(frozen=True)
class TerrainJob:
  index: int
  split: str
  family: str
  level: int
  motion_seed: int
  n_frames: int
  spec: dict = field(default_factory=dict)


def split_of(index: int) -> str:
  r = index % 10
  return "train" if r < 8 else ("val" if r == 8 else "test")


def mixed_terrain(level: int, rng: np.random.Generator) -> TerrainSpec:
  """Stairs (up or down, random heading) with one or two boxes scattered around the run-in."""
  tread = float(rng.uniform(0.25, 0.6))
  stairs = make_stairs(riser_for_level(level), tread, bool(rng.integers(2)), CurriculumTerrainCfg(),
                       yaw=float(rng.uniform(-math.pi, math.pi)))
  feats: list = [stairs]
  for _ in range(int(rng.integers(1, 3))):
    feats.append(Box(center=(float(rng.uniform(-1.5, 1.5)), float(rng.uniform(-1.5, 1.5))),
                     size=(float(rng.uniform(0.3, 0.9)), float(rng.uniform(0.3, 0.9))),
                     height=float(rng.uniform(0.04, 0.2)), yaw=float(rng.uniform(-math.pi, math.pi))))
  return TerrainSpec(tuple(feats), name=f"mixed_L{level}")


def heldout_terrain(family: str, rng: np.random.Generator) -> TerrainSpec:
  riser = float(rng.uniform(*HELDOUT_RISER_RANGE))
  feat = make_stairs(riser, HELDOUT_TREAD, family == "narrow_stairs_down", CurriculumTerrainCfg())
  return TerrainSpec((feat,), name=f"{family}_{riser:.3f}")


def plan_terrains(cfg: GenerateConfig) -> list[TerrainJob]:
  """Every terrain of the dataset, in order; deterministic in ``cfg.seed``."""
  if cfg.frames < 1 or cfg.frames_per_terrain < 1:
    raise ValueError("frames and frames_per_terrain must be >= 1")
  custom = load_terrain(cfg.terrain_spec) if cfg.terrain_spec else None
  held = cfg.heldout_frames if cfg.heldout_frames is not None else cfg.frames // 10
  n_main = math.ceil(cfg.frames / cfg.frames_per_terrain)
  n_held = 0 if custom is not None else math.ceil(held / cfg.frames_per_terrain)
  jobs = []
  for k in range(n_main + n_held):
    rng = np.random.default_rng([cfg.seed, k])
    if k < n_main:
      n = min(cfg.frames_per_terrain, cfg.frames - k * cfg.frames_per_terrain)
      split = split_of(k)
      if custom is not None:
        family, level, spec = "custom", -1, custom
      else:
        family = str(rng.choice(TRAIN_FAMILIES, p=TRAIN_FAMILY_WEIGHTS))
        level = int(rng.integers(0, NUM_LEVELS))
        spec = mixed_terrain(level, rng) if family == "mixed" else sample_terrain(family, level, rng)
    else:
      n = min(cfg.frames_per_terrain, held - (k - n_main) * cfg.frames_per_terrain)
      split, level = "heldout", -1
      family = HELDOUT_FAMILIES[(k - n_main) % len(HELDOUT_FAMILIES)]
      spec = heldout_terrain(family, rng)
    if cfg.structures and family != "custom":
      spec = add_structures(spec, np.random.default_rng([cfg.seed, k, STRUCTURE_STREAM]))
    jobs.append(TerrainJob(k, split, family, level, int(rng.integers(0, 2**31 - 1)), n, terrain_to_dict(spec)))
  assert all(f in FAMILIES + ("mixed", "custom") + HELDOUT_FAMILIES for f in (j.family for j in jobs))
  return jobs


@dataclass
class SyntheticFrame:
  """Same fields as ``omnistair.sim.pipeline.FrameSample``."""

  raw: np.ndarray
  invalid: np.ndarray
  gt: np.ndarray
  t: float
  info: dict


def synthetic_frames(spec: TerrainSpec, seed: int, n_frames: int, randomize_motion: bool = True
                     ) -> Iterator[SyntheticFrame]:
  """SYNTHETIC STAND-IN (tests only, no LiDAR): exact cell-centre heights at random poses, 5 mm
  noise, holes on risers (70 %), under the body (radius 0.3 m, 80 %), one random rectangle and
  15 % random cells."""
  rng = np.random.default_rng(seed)
  centers = GRID.centers_xy()
  for n in range(n_frames):
    bx, by = rng.uniform(-1.0, 3.5), rng.uniform(-0.6, 0.6)
    yaw = rng.uniform(-math.pi, math.pi) if randomize_motion else 0.0
    c, s = math.cos(yaw), math.sin(yaw)
    wx = bx + c * centers[..., 0] - s * centers[..., 1]
    wy = by + s * centers[..., 0] + c * centers[..., 1]
    z = float(height_at(spec, np.array(bx), np.array(by)))
    gt = (height_at(spec, wx, wy) - z).astype(np.float32)
    edge, _ = edge_flat_masks(gt)
    invalid = rng.random(GRID.shape) < 0.15
    invalid |= edge & (rng.random(GRID.shape) < 0.7)
    invalid |= (np.hypot(centers[..., 0], centers[..., 1]) < 0.3) & (rng.random(GRID.shape) < 0.8)
    i0, j0 = rng.integers(0, GRID.nx - 6), rng.integers(0, GRID.ny - 4)
    invalid[i0:i0 + rng.integers(2, 7), j0:j0 + rng.integers(2, 5)] = True
    raw = np.where(invalid, 0.0, gt + rng.normal(scale=0.005, size=GRID.shape)).astype(np.float32)
    yield SyntheticFrame(raw, invalid, gt, 0.1 * n, {"source": "synthetic"})


def _source(name: str) -> Callable:
  if name not in SOURCES:
    raise ValueError(f"source must be one of {list(SOURCES)}, got {name!r}")
  module, func = SOURCES[name].split(":")
  return getattr(importlib.import_module(module), func)


def run_job(job: TerrainJob, source: str, randomize_motion: bool, cell_statistic: str | None = None,
            walk_in: bool = False, warmup: float | None = None, noiseless: bool = False) -> FrameArrays:
  """Frames of one terrain (runs in a worker process)."""
  from omnistair.terrain.spec_file import parse_terrain

  spec = parse_terrain(job.spec, name=job.spec.get("name", "terrain"))
  kw = {"walk_in_warmup": True} if walk_in and source == "pipeline" else {}
  if source == "pipeline" and warmup is not None:
    kw["warmup"] = warmup
  if source == "pipeline" and noiseless:
    from omnistair.sim.pipeline import noiseless_sensing

    kw["lidar_cfg"], kw["odom_cfg"] = noiseless_sensing()
  if source == "pipeline" and cell_statistic is not None:
    from omnistair.perception.rolling_map import RollingMapCfg
    from omnistair.sim.pipeline import PipelineCfg

    kw["cfg"] = PipelineCfg(with_baseline=False, map=RollingMapCfg(cell_statistic=cell_statistic))
  raws, invs, gts, ts = [], [], [], []
  optional = {f: [] for f in OPTIONAL_FIELDS}
  for fr in _source(source)(spec, job.motion_seed, job.n_frames, randomize_motion=randomize_motion, **kw):
    raws.append(np.asarray(fr.raw, np.float32))
    invs.append(np.asarray(fr.invalid, bool))
    gts.append(np.asarray(fr.gt, np.float32))
    ts.append(float(fr.t))
    for f, got in optional.items():
      got.append(getattr(fr, f, None))
  if len(raws) != job.n_frames:
    raise RuntimeError(f"terrain {job.index}: source {source} gave {len(raws)} of {job.n_frames} frames")
  raw, inv, gt = np.stack(raws), np.stack(invs), np.stack(gts)
  raw = np.where(inv, 0.0, raw).astype(np.float32)
  if not (np.isfinite(raw).all() and np.isfinite(gt).all()):
    raise RuntimeError(f"terrain {job.index}: source {source} produced NaN/inf heights")
  edge, _ = edge_flat_masks(gt)
  kept = {f: _zero_invalid(np.stack(got), inv) for f, got in optional.items() if all(a is not None for a in got)}
  return FrameArrays(raw, inv, gt, edge, np.full(len(raws), job.index, np.int32), np.asarray(ts, np.float32), **kept)


def _zero_invalid(a: np.ndarray, inv: np.ndarray) -> np.ndarray:
  """A per-cell array [N, NX, NY, ...] as float32 with 0 in invalid cells."""
  return np.where(inv.reshape(inv.shape + (1,) * (a.ndim - inv.ndim)), 0.0, a).astype(np.float32)


def code_version() -> str:
  """git commit of the omnistair checkout (+ "-dirty" when sim/perception/terrain have local edits)."""
  import subprocess

  root = Path(__file__).resolve().parents[2]
  try:
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10,
                          check=True).stdout.strip()
    dirty = subprocess.run(["git", "status", "--porcelain", "--", "omnistair/sim", "omnistair/perception",
                            "omnistair/terrain"], cwd=root, capture_output=True, text=True, timeout=10).stdout.strip()
    return head + ("-dirty" if dirty else "")
  except (OSError, subprocess.SubprocessError):
    return "unknown"


def _run_job_star(args) -> FrameArrays:
  return run_job(*args)


def generate_dataset(cfg: GenerateConfig, progress: bool = True) -> dict:
  """Write a dataset directory; returns its meta (also written to ``out/meta.json``)."""
  from tqdm import tqdm

  plan = plan_terrains(cfg)
  jobs = [j for j in plan if cfg.splits is None or j.split in cfg.splits]
  version = code_version()  # at the start: the code the workers run, whatever changes meanwhile
  out = Path(cfg.out)
  out.mkdir(parents=True, exist_ok=True)
  pending: dict[str, list[FrameArrays]] = {s: [] for s in SPLITS}
  shards: dict[str, list[str]] = {s: [] for s in pending}
  counts = {s: 0 for s in pending}

  def flush(split: str, final: bool) -> None:
    buf = FrameArrays.concat(pending[split])
    start = 0
    while len(buf) - start >= cfg.shard_frames or (final and len(buf) - start > 0):
      part = buf.subset(np.arange(start, min(len(buf), start + cfg.shard_frames)))
      rel = f"{split}/shard_{len(shards[split]):05d}.npz"
      write_shard(out / rel, part)
      shards[split].append(rel)
      start += len(part)
    pending[split] = [buf.subset(np.arange(start, len(buf)))] if start < len(buf) else []

  total = sum(j.n_frames for j in jobs)
  t0 = time.perf_counter()
  stat, warmup = cfg.resolved_cell_statistic(), cfg.resolved_warmup()
  args = [(j, cfg.source, cfg.randomize_motion, stat, cfg.walk_in, warmup, cfg.noiseless) for j in jobs]
  bar = tqdm(total=total, unit="frame", desc="data generate", disable=not progress)
  ctx = mp.get_context("fork")
  pool = ctx.Pool(cfg.workers) if cfg.workers > 1 else None
  try:
    results = pool.imap(_run_job_star, args, chunksize=1) if pool else map(_run_job_star, args)
    for job, frames in zip(jobs, results):
      pending[job.split].append(frames)
      counts[job.split] += len(frames)
      flush(job.split, final=False)
      bar.update(len(frames))
      bar.set_postfix(fps=f"{bar.n / max(time.perf_counter() - t0, 1e-9):.1f}")
  finally:
    if pool:
      pool.close()
      pool.join()
    bar.close()
  for s in pending:
    flush(s, final=True)
  wall = time.perf_counter() - t0
  meta = {
    "format_version": FORMAT_VERSION,
    "source": SOURCES[cfg.source],
    "code_version": version,
    "config": {**{k: v for k, v in asdict(cfg).items() if k not in ("out", "workers")}, "cell_statistic": stat,
               "warmup": warmup,
               **({"structure_probabilities": dict(STRUCTURE_PROBABILITIES)} if cfg.structures else {})},
    "grid": {"nx": GRID.nx, "ny": GRID.ny, "resolution": GRID.resolution, "x_min": GRID.x_min, "y_min": GRID.y_min},
    "splits": {s: {"frames": counts[s], "terrains": sum(1 for j in jobs if j.split == s), "shards": shards[s]}
               for s in counts},
    "terrains": [{"index": j.index, "split": j.split, "family": j.family, "level": j.level,
                  "motion_seed": j.motion_seed, "frames": j.n_frames, "spec": j.spec} for j in plan],
  }
  (out / "meta.json").write_text(json.dumps(meta, indent=1, sort_keys=True))
  meta["wall_s"] = wall
  meta["frames_per_s"] = total / wall if wall > 0 else float("nan")
  return meta
