"""Built-in courses and the routes that walk them."""

from __future__ import annotations

import math
from pathlib import Path

from omnistair.sim.motion import Route, Segment
from omnistair.terrain.spec import Stairs, TerrainSpec
from omnistair.terrain.spec_file import load_terrain

COURSES_DIR = Path(__file__).resolve().parent.parent / "terrain" / "courses"
DEMO_COURSE = COURSES_DIR / "demo.yaml"


def demo_course() -> TerrainSpec:
  """Real 0.15 x 0.20 m stairs to a landing, a 0.28 m-tread flight down, a 0.25 m-tread side flight."""
  return load_terrain(DEMO_COURSE)


def demo_route() -> Route:
  """Forward ascent, stepping in place, turning, backward descent, lateral ascent, forward descent."""
  turn = math.pi / 2 / 2.5
  return Route((0.2, 0.0), 0.0, (
    Segment(4.0, vx=0.6, name="forward_ascent"),
    Segment(3.0, name="in_place"),
    Segment(2.5, wz=turn, name="turning"),
    Segment(4.6, vx=-0.5, name="backward_descent"),
    Segment(2.5, wz=-turn, name="turning_back"),
    Segment(4.6, vy=0.5, name="lateral_ascent"),
    Segment(5.0, vx=0.6, name="forward_descent"),
  ))


def stairs_traversals(f: Stairs, speed: float = 0.6, lateral_speed: float = 0.5,
                      in_place: float = 4.0) -> dict[str, Route]:
  """Routes over one flight along its centre line: forward/backward/lateral x up/down, in place.

  "up" walks toward the higher end whatever the sign of the risers.
  """
  ascending = sum(f.risers) >= 0
  u_lo, u_hi = -0.9, f.length - min(0.3, f.treads[-1] / 2)  # from before the first riser to the last tread
  c, s = math.cos(f.yaw), math.sin(f.yaw)

  def at(u):
    return (f.origin[0] + c * u, f.origin[1] + s * u)

  routes = {}
  for updown in ("up", "down"):
    forward_axis = 1.0 if (updown == "up") == ascending else -1.0  # +u or -u travel
    u0, u1 = (u_lo, u_hi) if forward_axis > 0 else (u_hi, u_lo)
    dist = abs(u1 - u0)
    travel = f.yaw if forward_axis > 0 else f.yaw + math.pi
    routes[f"forward_{updown}"] = Route(at(u0), travel, (Segment(dist / speed, vx=speed, name=f"forward_{updown}"),))
    routes[f"backward_{updown}"] = Route(at(u0), travel + math.pi,
                                         (Segment(dist / speed, vx=-speed, name=f"backward_{updown}"),))
    routes[f"lateral_{updown}"] = Route(at(u0), travel + math.pi / 2,
                                        (Segment(dist / lateral_speed, vy=-lateral_speed, name=f"lateral_{updown}"),))
  # Walk up onto the landing first (as a robot arrives there), then step in place.
  up = routes["forward_up"]
  routes["in_place_landing"] = Route(up.start_xy, up.start_yaw,
                                     up.segments + (Segment(in_place, name="in_place_landing"),))
  return routes


def structure_routes(spec: TerrainSpec, speed: float = 0.6, max_length: float = 6.0) -> dict[str, Route]:
  """Straight forward walks through, under or past each structure of a spec, keyed ``structure<i>/<type>``.

  Under a ceiling slab: across its centre along its yaw (at most ``max_length``, inside the slab);
  through a door frame: across it, 2 m before to 2 m after; past a table: along its long side, 0.25 m
  from its edge (so the top is in the local map); beside a handrail: along it, 0.3 m to its left
  (start to end); under an overhead flight: along its centre line from 1 m before to 1 m after it.
  """
  from omnistair.terrain.spec import DoorFrame, Handrail, Slab, Table

  def line(center, heading, length, name):
    c, s = math.cos(heading), math.sin(heading)
    start = (center[0] - c * length / 2, center[1] - s * length / 2)
    return Route(start, heading, (Segment(length / speed, vx=speed, name=name),))

  def offset(center, heading, side):
    c, s = math.cos(heading), math.sin(heading)
    return (center[0] - s * side, center[1] + c * side)

  routes = {}
  for i, f in enumerate(spec.features):
    key = f"structure{i}/{f.type}"
    if isinstance(f, Slab):
      length = min(max_length, max(0.5, f.size[0] - 1.0))
      routes[key] = line(f.center, f.yaw, length, "under_slab")
    elif isinstance(f, DoorFrame):
      routes[key] = line(f.center, f.yaw, 4.0, "through_door")
    elif isinstance(f, Table):
      routes[key] = line(offset(f.center, f.yaw, f.size[1] / 2 + 0.25), f.yaw, f.size[0] + 2.0, "past_table")
    elif isinstance(f, Handrail):
      dx, dy = f.end[0] - f.start[0], f.end[1] - f.start[1]
      heading = math.atan2(dy, dx)
      mid = ((f.start[0] + f.end[0]) / 2, (f.start[1] + f.end[1]) / 2)
      routes[key] = line(offset(mid, heading, 0.3), heading, math.hypot(dx, dy) + 1.0, "beside_handrail")
    elif isinstance(f, Stairs) and f.overhead:
      c, s = math.cos(f.yaw), math.sin(f.yaw)
      mid_u = (f.length - f.landing) / 2
      routes[key] = line((f.origin[0] + c * mid_u, f.origin[1] + s * mid_u), f.yaw, f.length + f.landing + 2.0,
                         "under_flight")
  return routes
