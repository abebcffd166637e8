"""Built-in courses and the routes that walk them."""

from __future__ import annotations

import math
from pathlib import Path

from omnistair.sim.motion import Route, Segment
from omnistair.terrain.spec import Stairs, TerrainSpec, load_terrain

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
