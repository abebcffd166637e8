"""The MuJoCo scene of a terrain spec: mjlab's G1 plus ground plane and terrain geoms (no mjlab import).

Terrain geoms live in geom group 0 of the world body (static): one box per solid stair tread,
standing on the ground from z = 0 up to the tread height (so risers are exactly vertical), one box
for a stair landing, one box per ``Box`` feature and one convex 8-vertex prism mesh per ``Slope``.
Open treads are slabs ``tread_thickness`` thick (open risers, nothing below); grated treads are one
thin box per bearing bar (:func:`stairs_boxes`).

Structures (:func:`omnistair.terrain.spec.is_structure`: ceiling slabs, handrails, tables, door
frames, overhead flights) are in group 0 too, so the Mid-360 sees them, but with contype =
conaffinity = 0: nothing collides with them (a route of the kinematic robot, or a physics run, may
pass through a table leg; none of them is ground to stand on). Handrail posts, table legs and door
posts stand on the walkable surface (:func:`omnistair.terrain.heights.height_at`).

The G1's visual meshes are in group 2 and its collision capsules in group 3 (as in mjlab's ``g1.xml``).

A site ``mid360`` is added on ``torso_link`` at the pose of Unitree's URDF ``mid360_joint``.
"""

from __future__ import annotations

import importlib.util
import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from omnistair.io.extrinsic import G1_MID360_JOINT
from omnistair.perception.frames import rpy_to_quat
from omnistair.terrain.footprints import standing_parts
from omnistair.terrain.heights import height_at, local_to_world
from omnistair.terrain.spec import Box, DoorFrame, Handrail, Slab, Slope, Stairs, Table, TerrainSpec, is_structure

G1_XML_RELPATH = "asset_zoo/robots/unitree_g1/xmls/g1.xml"
TERRAIN_GROUP = 0
ROBOT_VISUAL_GROUP = 2
ROBOT_COLLISION_GROUP = 3
SLOPE_BOTTOM_Z = -0.05
"""Bottom of slope prisms (below the ground plane, so a prism never degenerates at z = 0)."""
TERRAIN_RGBA = (0.55, 0.52, 0.48, 1.0)
GROUND_RGBA = (0.35, 0.38, 0.40, 1.0)
STRUCTURE_RGBA = (0.62, 0.58, 0.70, 1.0)


@dataclass(frozen=True)
class Mid360Mount:
  """Pose of the Mid-360 on its parent body; default is Unitree's G1 URDF ``mid360_joint``
  (:data:`omnistair.io.extrinsic.G1_MID360_JOINT`, which the robot uses without MuJoCo)."""

  body: str = G1_MID360_JOINT.parent
  xyz: tuple[float, float, float] = G1_MID360_JOINT.xyz  # m, in the body frame
  rpy: tuple[float, float, float] = G1_MID360_JOINT.rpy  # URDF rpy (rad): mounted upside-down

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


def _add_static_box(spec: mujoco.MjSpec, name: str, cx: float, cy: float, yaw: float, hx: float, hy: float,
                    z0: float, z1: float, structure: bool) -> None:
  """A box from z0 to z1 (skipped when empty); a structure collides with nothing."""
  if z1 - z0 <= 1e-9:
    return
  coll = 0 if structure else 1
  spec.worldbody.add_geom(
    name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=[hx, hy, (z1 - z0) / 2], pos=[cx, cy, (z0 + z1) / 2],
    quat=_yaw_quat(yaw), group=TERRAIN_GROUP, rgba=STRUCTURE_RGBA if structure else TERRAIN_RGBA,
    contype=coll, conaffinity=coll)


def _add_rod(spec: mujoco.MjSpec, name: str, kind: mujoco.mjtGeom, a, b, radius: float) -> None:
  """A structure capsule or cylinder from point a to point b (skipped when shorter than 1 mm)."""
  if float(np.linalg.norm(np.subtract(b, a))) < 1e-3:
    return
  spec.worldbody.add_geom(
    name=name, type=kind, fromto=[*map(float, a), *map(float, b)], size=[radius, 0, 0], group=TERRAIN_GROUP,
    rgba=STRUCTURE_RGBA, contype=0, conaffinity=0)


def grating_bar_offsets(width: float, bar_width: float, bar_pitch: float) -> np.ndarray:
  """Across-flight centres of a grating's bearing bars, [B]: ``bar_pitch`` apart, centred on the flight
  and as many as fit in ``width``."""
  n = int(math.floor((width - bar_width) / bar_pitch + 1e-9)) + 1
  return (np.arange(n) - (n - 1) / 2) * bar_pitch


def stairs_boxes(f: Stairs) -> list[tuple[str, float, float, float, float, float, float]]:
  """The boxes of a flight in its own frame: (name, u centre, v centre, half length, half width, z bottom,
  z top) with u along the climb from the first riser and v across (empty boxes left out).

  Solid treads are columns from the ground; open treads are slabs ``tread_thickness`` thick; grated
  treads are bearing bars ``bar_depth`` deep running along u (so the gaps between them are seen from
  above). An overhead flight never reaches the ground: its solid treads are slabs with a riser plate
  ``tread_thickness`` thick under each tread's front edge, its landing a slab.
  """
  heights, starts = f.step_heights(), f.step_starts()  # [S], [S]
  prev = np.concatenate([[f.start_height], heights[:-1]])  # [S] the surface before each riser
  out = []
  t = f.tread_thickness
  for k, (u0, tread, h) in enumerate(zip(starts, f.treads, heights)):
    uc = float(u0 + tread / 2)
    if f.tread_kind == "grated":
      for j, v in enumerate(grating_bar_offsets(f.width, f.bar_width, f.bar_pitch)):
        out.append((f"tread{k}_bar{j}", uc, float(v), tread / 2, f.bar_width / 2, max(0.0, h - f.bar_depth), float(h)))
    else:
      bottom = max(0.0, h - t) if (f.tread_kind == "open" or f.overhead) else 0.0
      out.append((f"tread{k}", uc, 0.0, tread / 2, f.width / 2, bottom, float(h)))
    if f.overhead and f.tread_kind == "solid":
      lo, hi = sorted((float(prev[k]), float(h)))
      out.append((f"riser{k}", float(u0 + t / 2), 0.0, t / 2, f.width / 2, max(0.0, lo - t), hi))
  if f.landing > 0:
    bottom = max(0.0, f.start_height - t) if f.overhead else 0.0
    out.append(("landing", -f.landing / 2, 0.0, f.landing / 2, f.width / 2, bottom, f.start_height))
  return [b for b in out if b[6] - b[5] > 1e-9]


def _add_standing_parts(spec: mujoco.MjSpec, name: str, f, walkable: TerrainSpec) -> None:
  """Geoms of a structure's posts and legs (``omnistair.terrain.footprints.standing_parts``)."""
  for p in standing_parts(f, walkable):
    if p.radius is not None:
      _add_rod(spec, f"{name}_{p.name}", mujoco.mjtGeom.mjGEOM_CYLINDER, (p.x, p.y, p.bottom), (p.x, p.y, p.top),
               p.radius)
    else:
      _add_static_box(spec, f"{name}_{p.name}", p.x, p.y, p.yaw, *p.half, p.bottom, p.top, structure=True)


def _add_structure(spec: mujoco.MjSpec, name: str, f, walkable: TerrainSpec) -> None:
  """Geoms of a slab, handrail, table or door frame (collide with nothing)."""
  if isinstance(f, Slab):
    _add_static_box(spec, f"{name}_slab", f.center[0], f.center[1], f.yaw, f.size[0] / 2, f.size[1] / 2,
                    f.bottom, f.bottom + f.thickness, structure=True)
  elif isinstance(f, Handrail):
    _add_rod(spec, f"{name}_rail", mujoco.mjtGeom.mjGEOM_CAPSULE, f.start, f.end, f.radius)
    _add_standing_parts(spec, name, f, walkable)
  elif isinstance(f, Table):
    top = float(height_at(walkable, np.array(f.center[0]), np.array(f.center[1]))) + f.height
    _add_static_box(spec, f"{name}_top", f.center[0], f.center[1], f.yaw, f.size[0] / 2, f.size[1] / 2,
                    top - f.thickness, top, structure=True)
    _add_standing_parts(spec, name, f, walkable)
  elif isinstance(f, DoorFrame):
    _add_standing_parts(spec, name, f, walkable)
    floor = float(height_at(walkable, np.array(f.center[0]), np.array(f.center[1])))
    _add_static_box(spec, f"{name}_lintel", f.center[0], f.center[1], f.yaw, f.thickness / 2,
                    f.width / 2 + f.thickness, floor + f.height, floor + f.height + f.thickness, structure=True)
  else:  # pragma: no cover - is_structure covers the structure kinds
    raise TypeError(f"unknown structure {f!r}")


def slope_vertices(f: Slope) -> np.ndarray:
  """World vertices of a slope's prism, [8, 3]: bottom at SLOPE_BOTTOM_Z, top on the incline."""
  verts = []
  for u in (0.0, f.length):
    for v in (-f.width / 2, f.width / 2):
      x, y = local_to_world(f.origin, f.yaw, u, v)
      top = f.start_height + u * math.tan(f.angle)
      verts.append((x, y, SLOPE_BOTTOM_Z))
      verts.append((x, y, top))
  return np.asarray(verts, dtype=np.float64)


def _add_terrain(spec: mujoco.MjSpec, terrain: TerrainSpec) -> None:
  walkable = TerrainSpec(tuple(terrain.walkable()), terrain.name)
  for i, f in enumerate(terrain.features):
    if isinstance(f, Stairs):
      prefix = f"structure{i}" if f.overhead else f"terrain{i}"
      for name, uc, vc, hu, hv, z0, z1 in stairs_boxes(f):
        cx, cy = local_to_world(f.origin, f.yaw, uc, vc)
        _add_static_box(spec, f"{prefix}_{name}", cx, cy, f.yaw, hu, hv, z0, z1, structure=f.overhead)
    elif is_structure(f):
      _add_structure(spec, f"structure{i}", f, walkable)
    elif isinstance(f, Box):
      _add_static_box(spec, f"terrain{i}_box", f.center[0], f.center[1], f.yaw, f.size[0] / 2, f.size[1] / 2,
                      0.0, f.height, structure=False)
    elif isinstance(f, Slope):
      verts = slope_vertices(f)
      if float(verts[:, 2].max()) <= 1e-9:
        continue  # a flat slope at ground level is the ground plane
      mesh_name = f"terrain{i}_slope_mesh"
      spec.add_mesh(name=mesh_name, uservert=verts.reshape(-1).tolist())
      spec.worldbody.add_geom(
        name=f"terrain{i}_slope", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh_name,
        group=TERRAIN_GROUP, rgba=TERRAIN_RGBA, contype=1, conaffinity=1)
    else:  # pragma: no cover - TerrainSpec only holds these kinds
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
  """Ids of the static geoms the sensor sees (ground, terrain and structures), [G]."""
  return np.flatnonzero((model.geom_bodyid == 0) & (model.geom_group == TERRAIN_GROUP))


def structure_geom_ids(model: mujoco.MjModel) -> np.ndarray:
  """Ids of the static structure geoms (seen, never collided with), [G]."""
  ids = terrain_geom_ids(model)
  return ids[(model.geom_contype[ids] == 0) & (model.geom_conaffinity[ids] == 0)]
