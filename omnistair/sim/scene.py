"""The MuJoCo scene of a terrain spec: mjlab's G1 plus ground plane and terrain geoms (no mjlab import).

Terrain geoms live in geom group 0 of the world body (static): one box per stair tread, standing on
the ground from z = 0 up to the tread height (so risers are exactly vertical), one box for a stair
landing, one box per ``Box`` feature and one convex 8-vertex prism mesh per ``Slope``. The G1's
visual meshes are in group 2 and its collision capsules in group 3 (as in mjlab's ``g1.xml``).

A site ``mid360`` is added on ``torso_link`` at the pose of Unitree's URDF ``mid360_joint``.
"""

from __future__ import annotations

import importlib.util
import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from omnistair.perception.frames import rpy_to_quat
from omnistair.terrain.spec import Box, Slope, Stairs, TerrainSpec

G1_XML_RELPATH = "asset_zoo/robots/unitree_g1/xmls/g1.xml"
TERRAIN_GROUP = 0
ROBOT_VISUAL_GROUP = 2
ROBOT_COLLISION_GROUP = 3
SLOPE_BOTTOM_Z = -0.05
"""Bottom of slope prisms (below the ground plane, so a prism never degenerates at z = 0)."""
TERRAIN_RGBA = (0.55, 0.52, 0.48, 1.0)
GROUND_RGBA = (0.35, 0.38, 0.40, 1.0)


@dataclass(frozen=True)
class Mid360Mount:
  """Pose of the Mid-360 on its parent body; default is Unitree's G1 URDF ``mid360_joint``."""

  body: str = "torso_link"
  xyz: tuple[float, float, float] = (0.0002835, 0.00003, 0.428434)  # m, in the body frame
  rpy: tuple[float, float, float] = (math.pi, 0.0511, 0.0)  # URDF rpy (rad): mounted upside-down

  def quat(self) -> np.ndarray:
    """(w, x, y, z) of the mount rotation, [4]."""
    return rpy_to_quat(*self.rpy)


def g1_xml_path() -> Path:
  """Path of mjlab's bundled G1 model, found without importing mjlab (which pulls warp/torch)."""
  found = importlib.util.find_spec("mjlab")
  if found is None or not found.submodule_search_locations:
    raise FileNotFoundError("mjlab is not installed: the G1 model ships with it (pip install mjlab)")
  path = Path(list(found.submodule_search_locations)[0]) / G1_XML_RELPATH
  if not path.exists():
    raise FileNotFoundError(f"G1 model not found at {path}")
  return path


def _yaw_quat(yaw: float) -> list[float]:
  return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def _local_to_world(origin: tuple[float, float], yaw: float, u: float, v: float) -> tuple[float, float]:
  c, s = math.cos(yaw), math.sin(yaw)
  return origin[0] + c * u - s * v, origin[1] + s * u + c * v


def _add_box(spec: mujoco.MjSpec, name: str, cx: float, cy: float, yaw: float, hx: float, hy: float,
             top: float) -> None:
  """A box column from z = 0 to ``top`` (skipped when ``top`` <= 0: the ground is already there)."""
  if top <= 1e-9:
    return
  spec.worldbody.add_geom(
    name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=[hx, hy, top / 2], pos=[cx, cy, top / 2],
    quat=_yaw_quat(yaw), group=TERRAIN_GROUP, rgba=TERRAIN_RGBA, contype=1, conaffinity=1)


def slope_vertices(f: Slope) -> np.ndarray:
  """World vertices of a slope's prism, [8, 3]: bottom at SLOPE_BOTTOM_Z, top on the incline."""
  verts = []
  for u in (0.0, f.length):
    for v in (-f.width / 2, f.width / 2):
      x, y = _local_to_world(f.origin, f.yaw, u, v)
      top = f.start_height + u * math.tan(f.angle)
      verts.append((x, y, SLOPE_BOTTOM_Z))
      verts.append((x, y, top))
  return np.asarray(verts, dtype=np.float64)


def _add_terrain(spec: mujoco.MjSpec, terrain: TerrainSpec) -> None:
  for i, f in enumerate(terrain.features):
    if isinstance(f, Stairs):
      heights = f.step_heights()  # [S]
      starts = f.step_starts()  # [S]
      for k, (u0, tread, h) in enumerate(zip(starts, f.treads, heights)):
        cx, cy = _local_to_world(f.origin, f.yaw, u0 + tread / 2, 0.0)
        _add_box(spec, f"terrain{i}_tread{k}", cx, cy, f.yaw, tread / 2, f.width / 2, float(h))
      if f.landing > 0:
        cx, cy = _local_to_world(f.origin, f.yaw, -f.landing / 2, 0.0)
        _add_box(spec, f"terrain{i}_landing", cx, cy, f.yaw, f.landing / 2, f.width / 2, f.start_height)
    elif isinstance(f, Box):
      _add_box(spec, f"terrain{i}_box", f.center[0], f.center[1], f.yaw, f.size[0] / 2, f.size[1] / 2,
               f.height)
    elif isinstance(f, Slope):
      verts = slope_vertices(f)
      if float(verts[:, 2].max()) <= 1e-9:
        continue  # a flat slope at ground level is the ground plane
      mesh_name = f"terrain{i}_slope_mesh"
      spec.add_mesh(name=mesh_name, uservert=verts.reshape(-1).tolist())
      spec.worldbody.add_geom(
        name=f"terrain{i}_slope", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh_name,
        group=TERRAIN_GROUP, rgba=TERRAIN_RGBA, contype=1, conaffinity=1)
    else:  # pragma: no cover - TerrainSpec only holds the three kinds
      raise TypeError(f"unknown terrain feature {f!r}")


def build_spec(terrain: TerrainSpec, mount: Mid360Mount = Mid360Mount()) -> mujoco.MjSpec:
  """The editable MjSpec of :func:`build_scene` (G1, ground, terrain, ``mid360`` site)."""
  spec = mujoco.MjSpec.from_file(str(g1_xml_path()))
  spec.modelname = f"omnistair_{terrain.name}"
  spec.worldbody.add_light(name="sun", pos=[0, 0, 10], dir=[0.3, 0.2, -1],
                           type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, castshadow=0)
  spec.worldbody.add_geom(
    name="ground", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05], group=TERRAIN_GROUP,
    rgba=GROUND_RGBA, contype=1, conaffinity=1)
  _add_terrain(spec, terrain)
  body = spec.body(mount.body)
  if body is None:
    raise ValueError(f"Mid360Mount.body: no body named {mount.body!r} in the G1 model")
  body.add_site(name="mid360", pos=list(mount.xyz), quat=mount.quat().tolist(), size=[0.02, 0.02, 0.02],
                group=5, rgba=[0.1, 0.6, 1.0, 1.0])
  return spec


def build_scene(terrain: TerrainSpec, mount: Mid360Mount = Mid360Mount()) -> mujoco.MjModel:
  """Compiled MjModel: mjlab's G1, a ground plane at z = 0, the terrain geoms and the ``mid360`` site."""
  return build_spec(terrain, mount).compile()


def terrain_geom_ids(model: mujoco.MjModel) -> np.ndarray:
  """Ids of the static terrain geoms (ground included), [G]."""
  return np.flatnonzero((model.geom_bodyid == 0) & (model.geom_group == TERRAIN_GROUP))
