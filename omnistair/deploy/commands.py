"""Velocity command sources: (vx, vy, wz) in the base frame (m/s, m/s, rad/s) at a given time.

On the robot a joystick or a topic feeds :class:`LatestCommand`; in simulation a
:class:`ScriptedCommand` plays a list of segments. Every source clamps to the ranges the policy was
trained on (``deploy.command`` metadata) and turns a non-finite command into zero (counted).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

AXES = ("lin_vel_x", "lin_vel_y", "ang_vel_z")


def clamp_to_ranges(cmd: np.ndarray, ranges: dict | None) -> np.ndarray:
  """``cmd`` [3] clamped per axis to ``ranges`` ({lin_vel_x: [lo, hi], ...}; missing axes unclamped)."""
  out = np.asarray(cmd, np.float64).copy()
  for i, a in enumerate(AXES):
    r = (ranges or {}).get(a)
    if r is not None:
      out[i] = min(max(out[i], float(r[0])), float(r[1]))
  return out


@dataclass(frozen=True)
class CommandSegment:
  duration: float  # s
  vx: float = 0.0
  vy: float = 0.0
  wz: float = 0.0


@dataclass
class ScriptedCommand:
  """Segments played one after another from ``start``; zero before ``start`` and after the last one."""

  segments: tuple[CommandSegment, ...]
  start: float = 0.0
  ranges: dict | None = None
  nonfinite: int = field(default=0, init=False)

  def __call__(self, t: float) -> np.ndarray:
    tau = t - self.start
    if tau >= 0:
      for s in self.segments:
        if tau < s.duration:
          v = np.array([s.vx, s.vy, s.wz], np.float64)
          if not np.isfinite(v).all():
            self.nonfinite += 1
            return np.zeros(3)
          return clamp_to_ranges(v, self.ranges)
        tau -= s.duration
    return np.zeros(3)

  @property
  def end(self) -> float:
    return self.start + sum(s.duration for s in self.segments)


@dataclass
class LatestCommand:
  """The newest command received (joystick, topic); zero when older than ``timeout_s``."""

  timeout_s: float = 0.5
  ranges: dict | None = None
  _cmd: np.ndarray = field(default_factory=lambda: np.zeros(3), init=False)
  _t: float = field(default=-math.inf, init=False)
  nonfinite: int = field(default=0, init=False)

  def set(self, t: float, vx: float, vy: float, wz: float) -> None:
    v = np.array([vx, vy, wz], np.float64)
    if not np.isfinite(v).all():
      self.nonfinite += 1
      return
    self._cmd, self._t = clamp_to_ranges(v, self.ranges), float(t)

  def __call__(self, t: float) -> np.ndarray:
    return self._cmd.copy() if t - self._t <= self.timeout_s else np.zeros(3)
