"""The paper's terrain curriculum (Sec. III-A-4): shared by data generation and the mjlab task.

Ten levels; every difficulty parameter is linear in the level:
``difficulty = level / (NUM_LEVELS - 1)``.

* stairs up / down: riser = difficulty * RISER_MAX (the paper samples risers in [0, 0.23] m),
  tread ~ U[TREAD_RANGE] (0.25-0.6 m) drawn per terrain;
* slopes up / down: angle = difficulty * SLOPE_MAX (0-0.4 rad);
* flat.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from omnistair.terrain.spec import Box, Slope, Stairs, TerrainSpec

NUM_LEVELS = 10
TREAD_RANGE = (0.25, 0.6)
RISER_RANGE = (0.0, 0.23)
SLOPE_RANGE = (0.0, 0.4)
FAMILIES = ("stairs_up", "stairs_down", "slope_up", "slope_down", "flat")


def difficulty(level: int) -> float:
  """Linear difficulty in [0, 1] of a curriculum level in [0, NUM_LEVELS)."""
  if not 0 <= level < NUM_LEVELS:
    raise ValueError(f"level must be in [0, {NUM_LEVELS}), got {level}")
  return level / (NUM_LEVELS - 1)


def riser_for_level(level: int) -> float:
  return RISER_RANGE[0] + difficulty(level) * (RISER_RANGE[1] - RISER_RANGE[0])


def slope_for_level(level: int) -> float:
  return SLOPE_RANGE[0] + difficulty(level) * (SLOPE_RANGE[1] - SLOPE_RANGE[0])


@dataclass(frozen=True)
class CurriculumTerrainCfg:
  """Layout of one generated sub-terrain (a straight flight around the origin)."""

  num_steps: int = 6
  width: float = 6.0
  """Wide enough that a robot-centric map away from the sides never shows them."""
  landing: float = 3.0
  run_in: float = 3.0


def make_stairs(riser: float, tread: float, descending: bool, cfg: CurriculumTerrainCfg = CurriculumTerrainCfg(),
                yaw: float = 0.0, origin: tuple[float, float] = (0.0, 0.0)) -> Stairs:
  """A straight flight: ``num_steps`` risers of ``riser`` m and treads of ``tread`` m, then a landing."""
  treads = (tread,) * (cfg.num_steps - 1) + (cfg.landing,)
  r = -riser if descending else riser
  start = cfg.num_steps * riser if descending else 0.0
  return Stairs(origin=origin, yaw=yaw, width=cfg.width, treads=treads, risers=(r,) * cfg.num_steps,
                start_height=start, landing=cfg.run_in if descending else 0.0)


def sample_terrain(family: str, level: int, rng: np.random.Generator,
                   cfg: CurriculumTerrainCfg = CurriculumTerrainCfg()) -> TerrainSpec:
  """One curriculum terrain of a family at a level, climbing along +x from x = 0."""
  if family not in FAMILIES:
    raise ValueError(f"family must be one of {FAMILIES}, got {family!r}")
  if family in ("stairs_up", "stairs_down"):
    tread = float(rng.uniform(*TREAD_RANGE))
    feat = make_stairs(riser_for_level(level), tread, family == "stairs_down", cfg)
    return TerrainSpec((feat,), name=f"{family}_L{level}")
  if family in ("slope_up", "slope_down"):
    ang = slope_for_level(level) * (-1.0 if family == "slope_down" else 1.0)
    length = 3.0
    start = max(0.0, -length * math.tan(ang))
    feats = [Slope(origin=(0.0, 0.0), yaw=0.0, length=length, width=cfg.width, angle=ang, start_height=start)]
    top = start + length * math.tan(ang)
    if top > 0:  # a plateau after an ascending slope
      feats.append(Box(center=(length + cfg.landing / 2, 0.0), size=(cfg.landing, cfg.width), height=top))
    if start > 0:  # a plateau before a descending slope
      feats.append(Box(center=(-cfg.run_in / 2, 0.0), size=(cfg.run_in, cfg.width), height=start))
    return TerrainSpec(tuple(feats), name=f"{family}_L{level}")
  return TerrainSpec((), name=f"flat_L{level}")
