"""Terrain specifications: a flat ground plane (z = 0) plus a list of features, as frozen dataclasses.

Walkable features (the terrain, and the ground truth): :class:`Stairs`, :class:`Slope`, :class:`Box`,
solid columns standing on the ground; where they overlap the highest surface wins. Descending features
(negative risers or angle) start at the total drop (``start_height``) so that they end at ground level.

Stairs may have see-through treads: ``tread_kind`` 'open' (slabs ``tread_thickness`` thick, open
risers, nothing below) or 'grated' (each tread a grating of bearing bars running along the climbing
direction, ``bar_width`` wide, ``bar_pitch`` apart, ``bar_depth`` deep; open risers). Their walkable
surface, and so the ground truth, is the tread's top as for solid stairs.

Structures (:func:`is_structure`) are seen by the sensor but are never walkable terrain (nor ground
truth): :class:`Slab` (a ceiling), :class:`Handrail`, :class:`Table`, :class:`DoorFrame` and stairs with
``overhead`` (the underside of a flight above). Tables and door frames stand on the walkable surface
under their centre; handrail posts go down to the walkable surface under them.

The YAML / JSON file of a spec, its validation and its plausibility warnings are
omnistair.terrain.spec_file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

TREAD_KINDS = ("solid", "open", "grated")
"""Stairs treads: solid columns, open slabs (open risers) or gratings of bearing bars (open risers)."""
OPEN_TREAD_THICKNESS = 0.04
"""m; default slab thickness of open treads (and of an overhead flight's treads)."""
GRATING_BAR_WIDTH = 0.005
"""m; default bearing-bar width of grated treads."""
GRATING_BAR_PITCH = 0.03
"""m; default centre-to-centre spacing of bearing bars."""
GRATING_BAR_DEPTH = 0.03
"""m; default bearing-bar depth (height)."""


@dataclass(frozen=True)
class Stairs:
  origin: tuple[float, float]
  yaw: float
  width: float
  treads: tuple[float, ...]
  risers: tuple[float, ...]
  start_height: float = 0.0
  landing: float = 0.0
  tread_kind: str = "solid"
  """solid | open | grated (:data:`TREAD_KINDS`)."""
  tread_thickness: float = OPEN_TREAD_THICKNESS
  """m; slab thickness of open treads and of an overhead flight's solid or open treads."""
  bar_width: float = GRATING_BAR_WIDTH
  bar_pitch: float = GRATING_BAR_PITCH
  bar_depth: float = GRATING_BAR_DEPTH
  overhead: bool = False
  """The underside of a flight above: a structure (seen, never walked; not in the ground truth)."""
  type: str = "stairs"

  def step_heights(self) -> np.ndarray:
    """Surface height of each tread, [S]."""
    return self.start_height + np.cumsum(self.risers)

  def step_starts(self) -> np.ndarray:
    """Along-axis start of each tread (the riser position), [S]."""
    return np.concatenate([[0.0], np.cumsum(self.treads)[:-1]])

  @property
  def length(self) -> float:
    return float(sum(self.treads))


@dataclass(frozen=True)
class Slope:
  origin: tuple[float, float]
  yaw: float
  length: float
  width: float
  angle: float
  start_height: float = 0.0
  type: str = "slope"


@dataclass(frozen=True)
class Box:
  center: tuple[float, float]
  size: tuple[float, float]
  height: float
  yaw: float = 0.0
  type: str = "box"


@dataclass(frozen=True)
class Slab:
  """A ceiling slab (structure): a box from ``bottom`` to ``bottom + thickness``."""

  center: tuple[float, float]
  size: tuple[float, float]
  bottom: float
  thickness: float = 0.3
  yaw: float = 0.0
  type: str = "slab"


@dataclass(frozen=True)
class Handrail:
  """A rail (structure): a capsule of ``radius`` from ``start`` to ``end`` (x, y, z in m), with posts
  of the same radius down to the walkable surface at both ends and every ``post_spacing`` between."""

  start: tuple[float, float, float]
  end: tuple[float, float, float]
  radius: float = 0.025
  post_spacing: float = 1.0
  type: str = "handrail"

  def post_xy(self) -> np.ndarray:
    """Horizontal positions of the posts along the rail, [P, 2] (P >= 2: both ends included)."""
    a, b = np.asarray(self.start), np.asarray(self.end)
    n = max(1, int(math.ceil(math.hypot(*(b[:2] - a[:2])) / self.post_spacing - 1e-9)))
    t = np.linspace(0.0, 1.0, n + 1)
    return a[:2] + t[:, None] * (b[:2] - a[:2])

  def z_at(self, t: np.ndarray) -> np.ndarray:
    """Rail centre height at fractions t in [0, 1] of its length."""
    return self.start[2] + np.asarray(t) * (self.end[2] - self.start[2])


@dataclass(frozen=True)
class Table:
  """A table (structure): a top of ``thickness`` whose upper face is at ``height`` above the walkable
  surface under its centre, on four square legs of side ``leg_size`` at the corners."""

  center: tuple[float, float]
  size: tuple[float, float]
  height: float
  yaw: float = 0.0
  thickness: float = 0.04
  leg_size: float = 0.05
  type: str = "table"


@dataclass(frozen=True)
class DoorFrame:
  """A door frame (structure): two posts and a lintel of square section ``thickness`` around an
  opening ``width`` wide (along the frame's local y) and ``height`` high; crossed along ``yaw``."""

  center: tuple[float, float]
  width: float
  height: float
  yaw: float = 0.0
  thickness: float = 0.1
  type: str = "door_frame"


Feature = Stairs | Slope | Box | Slab | Handrail | Table | DoorFrame
STRUCTURE_TYPES = (Slab, Handrail, Table, DoorFrame)


def is_structure(f: Feature) -> bool:
  """True for what the sensor sees but nobody walks on: slabs, handrails, tables, door frames and
  overhead flights; these are never part of the terrain height (:func:`omnistair.terrain.heights.height_at`)."""
  return isinstance(f, STRUCTURE_TYPES) or (isinstance(f, Stairs) and f.overhead)


@dataclass(frozen=True)
class TerrainSpec:
  features: tuple[Feature, ...] = field(default_factory=tuple)
  name: str = "terrain"

  def stairs(self) -> list[Stairs]:
    """The walkable flights (overhead flights are structures)."""
    return [f for f in self.features if isinstance(f, Stairs) and not f.overhead]

  def walkable(self) -> list[Feature]:
    """The features that make the terrain (the ground truth)."""
    return [f for f in self.features if not is_structure(f)]

  def structures(self) -> list[Feature]:
    """The features the sensor sees that are not terrain (:func:`is_structure`)."""
    return [f for f in self.features if is_structure(f)]


FEATURE_TYPES: dict[str, type] = {"stairs": Stairs, "slope": Slope, "box": Box, "slab": Slab, "handrail": Handrail,
                                  "table": Table, "door_frame": DoorFrame}
