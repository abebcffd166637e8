"""Omnidirectional base routes for the kinematically driven G1 (numpy only).

A :class:`Route` is a start pose and a list of body-frame velocity :class:`Segment` s; it is
integrated at a fixed step into base positions, headings and a gait phase.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

STEP_FREQUENCY = 1.0
"""Gait cycles per second (two steps per cycle); the gait runs while stepping in place too."""


@dataclass(frozen=True)
class Segment:
  """Constant body-frame command (vx forward, vy left in m/s, wz in rad/s) for ``duration`` s."""

  duration: float
  vx: float = 0.0
  vy: float = 0.0
  wz: float = 0.0
  name: str = ""
  gait: bool = True
  """False stands still (no stepping)."""


@dataclass(frozen=True)
class Route:
  start_xy: tuple[float, float]
  start_yaw: float
  segments: tuple[Segment, ...]

  @property
  def duration(self) -> float:
    return float(sum(s.duration for s in self.segments))


@dataclass(frozen=True)
class RouteSamples:
  """A route sampled every ``dt`` s; all arrays have T rows."""

  t: np.ndarray  # [T]
  xy: np.ndarray  # [T, 2]
  yaw: np.ndarray  # [T]
  v_body: np.ndarray  # [T, 2] commanded body-frame velocity
  phase: np.ndarray  # [T] gait phase in cycles
  stepping: np.ndarray  # [T] bool, gait active
  segment: np.ndarray  # [T] segment index


def sample_route(route: Route, dt: float) -> RouteSamples:
  """Integrate a route with explicit Euler steps of dt (vectorized with cumulative sums)."""
  durations = np.array([s.duration for s in route.segments])
  if durations.size == 0 or np.any(durations <= 0):
    raise ValueError("a route needs segments of positive duration")
  n = int(math.floor(durations.sum() / dt + 1e-9))
  t = np.arange(n) * dt
  seg = np.minimum(np.searchsorted(np.cumsum(durations), t, side="right"), len(durations) - 1)
  cmd = np.array([[s.vx, s.vy, s.wz, float(s.gait)] for s in route.segments])[seg]  # [T, 4]
  yaw = route.start_yaw + np.concatenate([[0.0], np.cumsum(cmd[:-1, 2] * dt)])
  c, s = np.cos(yaw), np.sin(yaw)
  vw = np.stack([c * cmd[:, 0] - s * cmd[:, 1], s * cmd[:, 0] + c * cmd[:, 1]], axis=-1)  # world velocity
  xy = np.asarray(route.start_xy) + np.concatenate([np.zeros((1, 2)), np.cumsum(vw[:-1] * dt, axis=0)])
  stepping = cmd[:, 3] > 0.5
  phase = np.concatenate([[0.0], np.cumsum(stepping[:-1] * STEP_FREQUENCY * dt)])
  return RouteSamples(t, xy, yaw, cmd[:, :2].copy(), phase, stepping, seg)


def random_route(rng: np.random.Generator, start_xy: tuple[float, float], start_yaw: float,
                 duration: float, max_speed: float = 0.7, max_yaw_rate: float = 0.8,
                 p_in_place: float = 0.2) -> Route:
  """Random omnidirectional segments of 1-3 s: any direction at 0-max_speed, turning, stepping in place."""
  segs = []
  total = 0.0
  while total < duration:
    d = float(rng.uniform(1.0, 3.0))
    if rng.random() < p_in_place:
      segs.append(Segment(d, 0.0, 0.0, float(rng.uniform(-0.3, 0.3)), "in_place"))
    else:
      heading = float(rng.uniform(-math.pi, math.pi))
      speed = float(rng.uniform(0.0, max_speed))
      segs.append(Segment(d, speed * math.cos(heading), speed * math.sin(heading),
                          float(rng.uniform(-max_yaw_rate, max_yaw_rate)), "walk"))
    total += d
  return Route(start_xy, start_yaw, tuple(segs))
