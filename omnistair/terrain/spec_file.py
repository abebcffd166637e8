"""The YAML / JSON file of a terrain spec: reading it with validation, and a spec back to plain data.

What the features are (the dataclasses :class:`TerrainSpec`, :class:`Stairs`, ...): omnistair.terrain.spec.

A spec file looks like::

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

Structures (seen by the sensor, never walked on; not in the ground truth)::

      - type: slab            # a ceiling: bottom face at `bottom`
        center: [0.0, 0.0]
        size: [20.0, 20.0]
        bottom: 5.0
        thickness: 0.3        # optional
      - type: handrail        # a rail from `start` to `end` (x, y, z), posts down to the terrain
        start: [1.0, 0.9, 0.9]
        end: [3.0, 0.9, 1.8]
        radius: 0.025         # optional
        post_spacing: 1.0     # optional
      - type: table           # top surface at `height`, four legs
        center: [-2.0, 2.0]
        size: [1.6, 0.8]
        height: 0.75
      - type: door_frame      # an opening `width` x `height`, crossed along `yaw`
        center: [-1.0, 0.0]
        width: 0.9
        height: 2.1
      - type: stairs          # the underside of a flight above: any stairs with `overhead: true`
        overhead: true
        origin: [0.0, -3.0]
        treads: [0.28, 0.28, 0.28, 1.0]
        risers: [0.17, 0.17, 0.17, 0.17]
        start_height: 2.6
        width: 1.2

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
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np

from omnistair.errors import InputFileError, InputWarning
from omnistair.terrain.spec import (FEATURE_TYPES, GRATING_BAR_DEPTH, GRATING_BAR_PITCH, GRATING_BAR_WIDTH,
                                    OPEN_TREAD_THICKNESS, TREAD_KINDS, Box, DoorFrame, Feature, Handrail, Slab,
                                    Slope, Stairs, Table, TerrainSpec)

MAX_PLAUSIBLE_RISER = 0.5
"""m; a higher riser warns (real stairs have 0.10-0.23 m risers)."""
MIN_PLAUSIBLE_TREAD = 0.1
"""m; a shorter tread (other than the last, the landing) warns (a G1 sole is 0.2 m long)."""
MAX_PLAUSIBLE_SLOPE = math.radians(45.0)
"""rad; a steeper slope warns."""
MIN_PLAUSIBLE_CLEARANCE = 1.5
"""m; a ceiling slab, lintel or overhead flight lower than this above the ground warns (the G1 is 1.32 m tall)."""
TABLE_HEIGHT_RANGE = (0.3, 1.2)
"""m; a table top outside this range warns."""
MAX_PLAUSIBLE_BAR_PITCH = 0.1
"""m; gratings with wider gaps between bearing bars warn (real ones: 25-41 mm)."""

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


def _vec3(feat: dict, key: str, where: str) -> tuple[float, float, float]:
  val = feat.get(key)
  if val is None:
    raise TerrainSpecError(f"{where}: missing field '{key}'")
  if (not isinstance(val, (list, tuple)) or len(val) != 3
      or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in val)):
    raise TerrainSpecError(f"{where}: field '{key}' must be a list of three finite numbers, got {val!r}")
  return (float(val[0]), float(val[1]), float(val[2]))


def _size2(feat: dict, key: str, where: str) -> tuple[float, float]:
  size = _vec2(feat, key, where)
  if size[0] <= 0 or size[1] <= 0:
    raise TerrainSpecError(f"{where}: field '{key}' must be positive, got {list(size)}")
  return size


def _flag(feat: dict, key: str, where: str, default: bool) -> bool:
  if key not in feat:
    return default
  val = feat[key]
  if not isinstance(val, bool):
    raise TerrainSpecError(f"{where}: field '{key}' must be true or false, got {val!r}")
  return val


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


STAIRS_OPTIONAL_DEFAULTS = {"tread_kind": "solid", "tread_thickness": OPEN_TREAD_THICKNESS,
                            "bar_width": GRATING_BAR_WIDTH, "bar_pitch": GRATING_BAR_PITCH,
                            "bar_depth": GRATING_BAR_DEPTH, "overhead": False}
"""Stairs fields :func:`terrain_to_dict` leaves out at their default (so older specs' dicts are unchanged)."""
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
    if f.overhead:
      low = float(min(f.start_height, f.step_heights().min())) - f.tread_thickness
      if low < MIN_PLAUSIBLE_CLEARANCE:
        _warn(where, f"overhead flight's underside at {low:g} m, below {MIN_PLAUSIBLE_CLEARANCE:g} m "
                     "(a robot walking under it would hit it; set 'start_height')")
    if f.tread_kind == "grated" and f.bar_pitch > MAX_PLAUSIBLE_BAR_PITCH:
      _warn(where, f"field 'bar_pitch' is {f.bar_pitch:g} m, above {MAX_PLAUSIBLE_BAR_PITCH:g} m "
                   "(bar pitches are in metres)")
  elif isinstance(f, Slab) and f.bottom < MIN_PLAUSIBLE_CLEARANCE:
    _warn(where, f"field 'bottom' is {f.bottom:g} m, below {MIN_PLAUSIBLE_CLEARANCE:g} m (a ceiling the robot hits)")
  elif isinstance(f, DoorFrame) and f.height < MIN_PLAUSIBLE_CLEARANCE:
    _warn(where, f"field 'height' is {f.height:g} m, below {MIN_PLAUSIBLE_CLEARANCE:g} m (a door the robot hits)")
  elif isinstance(f, Table) and not TABLE_HEIGHT_RANGE[0] <= f.height <= TABLE_HEIGHT_RANGE[1]:
    _warn(where, f"field 'height' is {f.height:g} m, outside {TABLE_HEIGHT_RANGE[0]:g}-{TABLE_HEIGHT_RANGE[1]:g} m "
                 "(heights are in metres)")
  elif isinstance(f, Slope) and abs(f.angle) > MAX_PLAUSIBLE_SLOPE:
    _warn(where, f"field 'angle' is {f.angle:g} rad, steeper than {math.degrees(MAX_PLAUSIBLE_SLOPE):.0f} deg "
                 "(angles are in radians)")


def _parse_feature(feat: Any, index: int, source: str = "") -> Feature:
  if not isinstance(feat, dict):
    raise TerrainSpecError(f"{source}feature {index}: must be a mapping, got {type(feat).__name__}")
  kind = feat.get("type")
  if kind not in FEATURE_TYPES:
    raise TerrainSpecError(f"{source}feature {index}: field 'type' must be one of {', '.join(FEATURE_TYPES)}; got "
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
    kind = feat.get("tread_kind", "solid")
    if kind not in TREAD_KINDS:
      raise TerrainSpecError(f"{where}: field 'tread_kind' must be one of {', '.join(TREAD_KINDS)}; got "
                             f"{kind!r}{nearest(str(kind), list(TREAD_KINDS))}")
    overhead = _flag(feat, "overhead", where, default=False)
    applies = {"tread_thickness": kind == "open" or (overhead and kind == "solid"),
               **{k: kind == "grated" for k in ("bar_width", "bar_pitch", "bar_depth")}}
    for key, ok in applies.items():
      if key in feat and not ok:
        need = "tread_kind open (or an overhead flight's solid treads)" if key == "tread_thickness" else \
          "tread_kind grated"
        raise TerrainSpecError(f"{where}: field '{key}' applies to {need} only (tread_kind is {kind!r})")
    bars = {k: _num(feat, k, where, default=STAIRS_OPTIONAL_DEFAULTS[k], positive=True)
            for k in ("bar_width", "bar_pitch", "bar_depth")}
    if bars["bar_width"] >= bars["bar_pitch"]:
      raise TerrainSpecError(f"{where}: field 'bar_width' ({bars['bar_width']:g}) must be below 'bar_pitch' "
                             f"({bars['bar_pitch']:g}): the bars would close the grating")
    return Stairs(_vec2(feat, "origin", where), _num(feat, "yaw", where, default=0.0),
                  _num(feat, "width", where, positive=True), treads, risers, start,
                  _num(feat, "landing", where, default=0.0), kind,
                  _num(feat, "tread_thickness", where, default=OPEN_TREAD_THICKNESS, positive=True),
                  overhead=overhead, **bars)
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
    return Box(_vec2(feat, "center", where), _size2(feat, "size", where), _num(feat, "height", where, positive=True),
               _num(feat, "yaw", where, default=0.0))
  if kind == "slab":
    return Slab(_vec2(feat, "center", where), _size2(feat, "size", where), _num(feat, "bottom", where, positive=True),
                _num(feat, "thickness", where, default=0.3, positive=True), _num(feat, "yaw", where, default=0.0))
  if kind == "handrail":
    start, end = _vec3(feat, "start", where), _vec3(feat, "end", where)
    if math.hypot(end[0] - start[0], end[1] - start[1]) < 1e-6:
      raise TerrainSpecError(f"{where}: fields 'start' and 'end' must be apart horizontally, got {list(start)} "
                             f"and {list(end)}")
    if min(start[2], end[2]) <= 0:
      raise TerrainSpecError(f"{where}: the rail must be above the ground (z > 0), got z {start[2]:g} and {end[2]:g}")
    return Handrail(start, end, _num(feat, "radius", where, default=0.025, positive=True),
                    _num(feat, "post_spacing", where, default=1.0, positive=True))
  if kind == "table":
    size = _size2(feat, "size", where)
    height = _num(feat, "height", where, positive=True)
    thickness = _num(feat, "thickness", where, default=0.04, positive=True)
    leg = _num(feat, "leg_size", where, default=0.05, positive=True)
    if thickness >= height:
      raise TerrainSpecError(f"{where}: field 'thickness' ({thickness:g}) must be below 'height' ({height:g})")
    if leg > min(size) / 2:
      raise TerrainSpecError(f"{where}: field 'leg_size' ({leg:g}) must be at most half the smaller side of 'size'")
    return Table(_vec2(feat, "center", where), size, height, _num(feat, "yaw", where, default=0.0), thickness, leg)
  if kind == "door_frame":
    return DoorFrame(_vec2(feat, "center", where), _num(feat, "width", where, positive=True),
                     _num(feat, "height", where, positive=True), _num(feat, "yaw", where, default=0.0),
                     _num(feat, "thickness", where, default=0.1, positive=True))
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


def _applies(f: Stairs, key: str) -> bool:
  """Whether a stairs field is one :func:`parse_terrain` accepts for this flight's tread kind."""
  if key == "tread_thickness":
    return f.tread_kind == "open" or (f.overhead and f.tread_kind == "solid")
  return f.tread_kind == "grated"


def terrain_to_dict(spec: TerrainSpec) -> dict:
  """Plain-data form of a spec (round-trips through :func:`parse_terrain`)."""
  feats = []
  for f in spec.features:
    d = {k: (list(v) if isinstance(v, tuple) else v) for k, v in f.__dict__.items()}
    if isinstance(f, Stairs):  # the see-through / overhead fields only where they say something
      d = {k: v for k, v in d.items() if k not in STAIRS_OPTIONAL_DEFAULTS or (
        v != STAIRS_OPTIONAL_DEFAULTS[k] and (k in ("tread_kind", "overhead") or _applies(f, k)))}
    feats.append(d)
  return {"name": spec.name, "features": feats}
