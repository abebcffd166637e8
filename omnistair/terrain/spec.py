"""Terrain specifications: a flat ground plane (z = 0) plus a list of features.

A spec file (YAML or JSON) looks like::

    features:
      - type: stairs          # first riser's foot at `origin`, climbing along `yaw`
        origin: [1.0, 0.0]
        yaw: 0.0
        width: 1.5
        treads: [0.30, 0.30, 1.2]     # per step (m); the last one is the top landing
        risers: [0.15, 0.15, 0.15]    # per step (m); negative for descending
        start_height: 0.0             # optional: surface height before the first riser
        landing: 0.0                  # optional: platform length before the first riser
      - type: slope
        origin: [0.0, 3.0]
        yaw: 1.57
        length: 2.0
        width: 1.5
        angle: 0.2                    # rad; negative for descending
      - type: box
        center: [3.0, 3.0]
        size: [1.0, 1.0]
        height: 0.2
        yaw: 0.0                      # optional

Features are solid columns standing on the ground; where they overlap the highest surface wins.
Descending features (negative risers or angle) default their ``start_height`` to the total drop
so that they end at ground level.

A field that is not one of a feature's fields is an error that names it and the nearest known
field (a misspelt ``yow`` would otherwise leave the flight at yaw 0); values that parse but no
stairs the G1 walks have (a riser above :data:`MAX_PLAUSIBLE_RISER`, a tread below
:data:`MIN_PLAUSIBLE_TREAD`, a slope steeper than :data:`MAX_PLAUSIBLE_SLOPE`) give an
:class:`omnistair.errors.InputWarning` (often a value in cm or degrees instead of m or rad).
"""

from __future__ import annotations

import difflib
import json
import math
import warnings
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from omnistair.errors import InputFileError, InputWarning

MAX_PLAUSIBLE_RISER = 0.5
"""m; a higher riser warns (real stairs have 0.10-0.23 m risers)."""
MIN_PLAUSIBLE_TREAD = 0.1
"""m; a shorter tread (other than the last, the landing) warns (a G1 sole is 0.2 m long)."""
MAX_PLAUSIBLE_SLOPE = math.radians(45.0)
"""rad; a steeper slope warns."""


class TerrainSpecError(InputFileError):
  """A terrain spec is malformed; the message names the file, the feature and the field."""


def nearest(key: str, known: list[str]) -> str:
  """`` (did you mean 'yaw'?)`` for the known name closest to ``key``, or '' when none is close."""
  close = difflib.get_close_matches(key, known, n=1, cutoff=0.6)
  return f" (did you mean {close[0]!r}?)" if close else ""


def _check_keys(data: dict, known: list[str], where: str) -> None:
  for key in data:
    if key not in known:
      raise TerrainSpecError(f"{where}: unknown field {str(key)!r}{nearest(str(key), known)}; "
                             f"the fields are {', '.join(known)}")


def _num(feat: dict, key: str, where: str, default: float | None = None, positive: bool = False) -> float:
  if key not in feat:
    if default is None:
      raise TerrainSpecError(f"{where}: missing field '{key}'")
    return default
  val = feat[key]
  if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val):
    raise TerrainSpecError(f"{where}: field '{key}' must be a finite number, got {val!r}")
  if positive and val <= 0:
    raise TerrainSpecError(f"{where}: field '{key}' must be > 0, got {val!r}")
  return float(val)


def _vec2(feat: dict, key: str, where: str) -> tuple[float, float]:
  val = feat.get(key)
  if val is None:
    raise TerrainSpecError(f"{where}: missing field '{key}'")
  if (not isinstance(val, (list, tuple)) or len(val) != 2
      or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in val)):
    raise TerrainSpecError(f"{where}: field '{key}' must be a list of two finite numbers, got {val!r}")
  return (float(val[0]), float(val[1]))


def _list(feat: dict, key: str, where: str, positive: bool) -> tuple[float, ...]:
  val = feat.get(key)
  if val is None:
    raise TerrainSpecError(f"{where}: missing field '{key}'")
  if not isinstance(val, (list, tuple)) or len(val) == 0:
    raise TerrainSpecError(f"{where}: field '{key}' must be a non-empty list, got {val!r}")
  out = []
  for k, v in enumerate(val):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
      raise TerrainSpecError(f"{where}: field '{key}[{k}]' must be a finite number, got {v!r}")
    if positive and v <= 0:
      raise TerrainSpecError(f"{where}: field '{key}[{k}]' must be > 0, got {v!r}")
    out.append(float(v))
  return tuple(out)


@dataclass(frozen=True)
class Stairs:
  origin: tuple[float, float]
  yaw: float
  width: float
  treads: tuple[float, ...]
  risers: tuple[float, ...]
  start_height: float = 0.0
  landing: float = 0.0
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


Feature = Stairs | Slope | Box


@dataclass(frozen=True)
class TerrainSpec:
  features: tuple[Feature, ...] = field(default_factory=tuple)
  name: str = "terrain"

  def stairs(self) -> list[Stairs]:
    return [f for f in self.features if isinstance(f, Stairs)]


FEATURE_TYPES: dict[str, type] = {"stairs": Stairs, "slope": Slope, "box": Box}
TOP_LEVEL_KEYS = ["name", "features"]


def _warn(where: str, message: str) -> None:
  warnings.warn(f"{where}: {message}", InputWarning, stacklevel=4)


def _check_plausible(f: Feature, where: str) -> None:
  """Warn about values no real stairs or slope has (see the module docstring)."""
  if isinstance(f, Stairs):
    for k, r in enumerate(f.risers):
      if abs(r) > MAX_PLAUSIBLE_RISER:
        _warn(where, f"field 'risers[{k}]' is {r:g} m, above {MAX_PLAUSIBLE_RISER:g} m (risers are in metres)")
        break
    for k, t in enumerate(f.treads[:-1]):
      if t < MIN_PLAUSIBLE_TREAD:
        _warn(where, f"field 'treads[{k}]' is {t:g} m, below {MIN_PLAUSIBLE_TREAD:g} m (shorter than half a sole)")
        break
  elif isinstance(f, Slope) and abs(f.angle) > MAX_PLAUSIBLE_SLOPE:
    _warn(where, f"field 'angle' is {f.angle:g} rad, steeper than {math.degrees(MAX_PLAUSIBLE_SLOPE):.0f} deg "
                 "(angles are in radians)")


def _parse_feature(feat: Any, index: int, source: str = "") -> Feature:
  if not isinstance(feat, dict):
    raise TerrainSpecError(f"{source}feature {index}: must be a mapping, got {type(feat).__name__}")
  kind = feat.get("type")
  if kind not in FEATURE_TYPES:
    raise TerrainSpecError(f"{source}feature {index}: field 'type' must be one of stairs, slope, box; got "
                           f"{kind!r}{nearest(str(kind), list(FEATURE_TYPES))}")
  where = f"{source}feature {index} ({kind})"
  _check_keys(feat, [f.name for f in fields(FEATURE_TYPES[kind])], where)
  out = _build_feature(feat, kind, where)
  _check_plausible(out, where)
  return out


def _build_feature(feat: dict, kind: str, where: str) -> Feature:
  if kind == "stairs":
    treads = _list(feat, "treads", where, positive=True)
    risers = _list(feat, "risers", where, positive=False)
    if len(treads) != len(risers):
      raise TerrainSpecError(f"{where}: fields 'treads' and 'risers' must have the same length "
                             f"({len(treads)} != {len(risers)})")
    drop = -min(0.0, float(np.min(np.cumsum(risers))))
    start = _num(feat, "start_height", where, default=drop)
    heights = start + np.cumsum(risers)
    if start < 0 or np.any(heights < -1e-9):
      raise TerrainSpecError(f"{where}: field 'start_height' ({start}) leaves steps below the ground")
    return Stairs(_vec2(feat, "origin", where), _num(feat, "yaw", where, default=0.0),
                  _num(feat, "width", where, positive=True), treads, risers, start,
                  _num(feat, "landing", where, default=0.0))
  if kind == "slope":
    length = _num(feat, "length", where, positive=True)
    angle = _num(feat, "angle", where)
    if abs(angle) >= math.pi / 2 - 1e-3:
      raise TerrainSpecError(f"{where}: field 'angle' must be within (-pi/2, pi/2), got {angle}")
    drop = max(0.0, -length * math.tan(angle))
    start = _num(feat, "start_height", where, default=drop)
    if start < 0 or start + length * math.tan(angle) < -1e-9:
      raise TerrainSpecError(f"{where}: field 'start_height' ({start}) leaves the slope below the ground")
    return Slope(_vec2(feat, "origin", where), _num(feat, "yaw", where, default=0.0), length,
                 _num(feat, "width", where, positive=True), angle, start)
  if kind == "box":
    size = _vec2(feat, "size", where)
    if size[0] <= 0 or size[1] <= 0:
      raise TerrainSpecError(f"{where}: field 'size' must be positive, got {list(size)}")
    return Box(_vec2(feat, "center", where), size, _num(feat, "height", where, positive=True),
               _num(feat, "yaw", where, default=0.0))
  raise AssertionError(kind)


def parse_terrain(data: Any, name: str = "terrain", source: str | None = None) -> TerrainSpec:
  """Validate a decoded spec (dict with a ``features`` list) into a :class:`TerrainSpec`.

  ``source`` (the file's path) starts every error and warning message.
  """
  src = f"{source}: " if source else ""
  if not isinstance(data, dict) or "features" not in data:
    raise TerrainSpecError(f"{src or 'terrain spec: '}top level must be a mapping with a 'features' list")
  _check_keys(data, TOP_LEVEL_KEYS, f"{src}top level" if src else "terrain spec")
  feats = data["features"]
  if not isinstance(feats, list):
    raise TerrainSpecError(f"{src or 'terrain spec: '}field 'features' must be a list")
  return TerrainSpec(tuple(_parse_feature(f, k, src) for k, f in enumerate(feats)), str(data.get("name", name)))


def load_terrain(path: str | Path) -> TerrainSpec:
  """Read a YAML or JSON terrain spec file; every problem is a :class:`TerrainSpecError` naming the file."""
  path = Path(path)
  if not path.exists():
    raise TerrainSpecError(f"terrain spec file not found: {path}")
  if not path.is_file():
    raise TerrainSpecError(f"terrain spec {path}: not a file")
  try:
    text = path.read_text(encoding="utf-8")
  except (OSError, UnicodeDecodeError) as e:
    raise TerrainSpecError(f"terrain spec {path}: cannot be read as UTF-8 text ({e})") from e
  if path.suffix.lower() == ".json":
    try:
      data = json.loads(text)
    except json.JSONDecodeError as e:
      raise TerrainSpecError(f"{path}: malformed JSON at line {e.lineno}, column {e.colno}: {e.msg}") from e
  else:
    import yaml

    try:
      data = yaml.safe_load(text)
    except yaml.YAMLError as e:
      mark = getattr(e, "problem_mark", None)
      at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
      problem = getattr(e, "problem", None) or str(e).splitlines()[0]
      raise TerrainSpecError(f"{path}: malformed YAML{at}: {problem}") from e
  return parse_terrain(data, name=path.stem, source=str(path))


def terrain_to_dict(spec: TerrainSpec) -> dict:
  """Plain-data form of a spec (round-trips through :func:`parse_terrain`)."""
  feats = []
  for f in spec.features:
    d = {k: (list(v) if isinstance(v, tuple) else v) for k, v in f.__dict__.items()}
    feats.append(d)
  return {"name": spec.name, "features": feats}
