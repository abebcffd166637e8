"""Sub-terrains of the paper's curriculum (Sec. III-A-4) on mjlab's generator.

Stairs: pyramid (spawn on top, walk down: ``stairs_down``) and inverted pyramid (spawn in the
pit, walk up: ``stairs_up``) so that every direction of travel, forward, backward and lateral,
crosses risers. Risers grow linearly with the row (= curriculum level) over RISER_RANGE, treads
are drawn per sub-terrain from U[TREAD_RANGE]. Slopes: pyramid slopes with the angle (rad)
linear in the level over SLOPE_RANGE. Plus flat ground.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from mjlab.terrains import (
  BoxFlatTerrainCfg,
  BoxInvertedPyramidStairsTerrainCfg,
  BoxPyramidStairsTerrainCfg,
  HfPyramidSlopedTerrainCfg,
  TerrainGeneratorCfg,
)
from mjlab.terrains.terrain_generator import TerrainOutput
from omnistair.terrain.curriculum import NUM_LEVELS, RISER_RANGE, SLOPE_RANGE, TREAD_RANGE


@dataclass(kw_only=True)
class RandomTreadPyramidStairsCfg(BoxPyramidStairsTerrainCfg):
  """Pyramid stairs (descending from the spawn) with the tread drawn from ``tread_range``."""

  step_width: float = 0.3
  tread_range: tuple[float, float] = TREAD_RANGE

  def function(self, difficulty: float, spec: mujoco.MjSpec, rng: np.random.Generator) -> TerrainOutput:
    tread = float(rng.uniform(*self.tread_range))
    return BoxPyramidStairsTerrainCfg.function(replace(self, step_width=tread), difficulty, spec, rng)


@dataclass(kw_only=True)
class RandomTreadInvertedPyramidStairsCfg(BoxInvertedPyramidStairsTerrainCfg):
  """Inverted pyramid stairs (ascending from the spawn) with the tread drawn from ``tread_range``."""

  step_width: float = 0.3
  tread_range: tuple[float, float] = TREAD_RANGE

  def function(self, difficulty: float, spec: mujoco.MjSpec, rng: np.random.Generator) -> TerrainOutput:
    tread = float(rng.uniform(*self.tread_range))
    return BoxInvertedPyramidStairsTerrainCfg.function(replace(self, step_width=tread), difficulty, spec, rng)


@dataclass(kw_only=True)
class AnglePyramidSlopeCfg(HfPyramidSlopedTerrainCfg):
  """Pyramid slope whose angle (rad, not rise/run) is linear in the difficulty."""

  slope_range: tuple[float, float] = (0.0, 0.0)
  angle_range: tuple[float, float] = SLOPE_RANGE

  def function(self, difficulty: float, spec: mujoco.MjSpec, rng: np.random.Generator) -> TerrainOutput:
    angle = self.angle_range[0] + difficulty * (self.angle_range[1] - self.angle_range[0])
    grad = math.tan(angle)
    return HfPyramidSlopedTerrainCfg.function(replace(self, slope_range=(grad, grad)), difficulty, spec, rng)


def stairs_terrain_generator_cfg(
  size: float = 8.0,
  platform_width: float = 2.0,
  border_width: float = 0.5,
  proportions: dict[str, float] | None = None,
  riser_range: tuple[float, float] = RISER_RANGE,
  tread_range: tuple[float, float] = TREAD_RANGE,
  angle_range: tuple[float, float] = SLOPE_RANGE,
  num_rows: int = NUM_LEVELS,
) -> TerrainGeneratorCfg:
  """The five-family curriculum grid: one column per family, one row per level."""
  p = {"stairs_up": 0.25, "stairs_down": 0.25, "slope_up": 0.15, "slope_down": 0.15, "flat": 0.2}
  p.update(proportions or {})
  stairs = dict(step_height_range=riser_range, tread_range=tread_range, platform_width=platform_width,
                border_width=border_width)
  slope = dict(angle_range=angle_range, platform_width=platform_width, border_width=0.25,
               horizontal_scale=0.05)
  return TerrainGeneratorCfg(
    size=(size, size),
    border_width=20.0,
    num_rows=num_rows,
    num_cols=5,
    curriculum=True,
    difficulty_range=(0.0, 1.0),
    sub_terrains={
      "stairs_up": RandomTreadInvertedPyramidStairsCfg(proportion=p["stairs_up"], **stairs),
      "stairs_down": RandomTreadPyramidStairsCfg(proportion=p["stairs_down"], **stairs),
      "slope_up": AnglePyramidSlopeCfg(proportion=p["slope_up"], inverted=True, **slope),
      "slope_down": AnglePyramidSlopeCfg(proportion=p["slope_down"], inverted=False, **slope),
      "flat": BoxFlatTerrainCfg(proportion=p["flat"]),
    },
    add_lights=True,
  )
