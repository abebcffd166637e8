"""MDP terms of the omnistair stair task (mjlab conventions: functions of env -> Tensor[B])."""

from omnistair.tasks.mdp.curriculums import level_moves, terrain_levels  # noqa: F401
from omnistair.tasks.mdp.observations import (  # noqa: F401
  FEET_SITES, MapNoiseCfg, base_yaw, get_height_field, grid_centers, grid_points_w, height_map,
  local_height_map, sites_pos_w, support_z,
)
from omnistair.tasks.mdp.rewards import *  # noqa: F401, F403
from omnistair.tasks.mdp.terrains import (  # noqa: F401
  AnglePyramidSlopeCfg, RandomTreadInvertedPyramidStairsCfg, RandomTreadPyramidStairsCfg,
  stairs_terrain_generator_cfg,
)
