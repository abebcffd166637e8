"""The faults the simulated G1 injects at given times (``deploy bridge --fault NAME@SECONDS``).

* ``stop-odometry``: no more odometry;
* ``corrupt-lowstate``: every other state's CRC wrong for 1 s;
* ``huge-cloud``: the next cloud has 10^6 points;
* ``nan-cloud``: the next cloud's points are NaN.
"""

from __future__ import annotations

import math

FAULTS = ("stop-odometry", "corrupt-lowstate", "huge-cloud", "nan-cloud")
CORRUPT_LOWSTATE_S = 1.0


def parse_faults(items) -> tuple[tuple[str, float], ...]:
  """'name@seconds' strings -> (name, seconds); ValueError naming a bad one."""
  out = []
  for s in items:
    name, _, at = str(s).partition("@")
    try:
      t = float(at)
    except ValueError:
      t = math.nan
    if name not in FAULTS or not math.isfinite(t) or t < 0:
      raise ValueError(f"fault {s!r} is not NAME@SECONDS with NAME one of {', '.join(FAULTS)}")
    out.append((name, t))
  return tuple(out)


class FaultSchedule:
  """The faults of a run in time order: :meth:`advance` to the simulated time, then ask what they do."""

  def __init__(self, faults: tuple[tuple[str, float], ...]):
    self.pending = sorted(faults, key=lambda f: f[1])
    self.odometry_on = True
    self.corrupt_until = -1.0
    self.special_clouds: list[str] = []
    """Cloud faults due, oldest first, each taken by the next cloud that is cast."""

  def advance(self, t: float) -> None:
    """Start the faults due at time t."""
    while self.pending and self.pending[0][1] <= t:
      name, _ = self.pending.pop(0)
      if name == "stop-odometry":
        self.odometry_on = False
      elif name == "corrupt-lowstate":
        self.corrupt_until = t + CORRUPT_LOWSTATE_S
      else:
        self.special_clouds.append(name)

  def corrupt_state(self, t: float, step: int) -> bool:
    """Whether the state of physics step ``step`` at time t goes out with a wrong CRC."""
    return t < self.corrupt_until and step % 2 == 0

  def next_cloud(self) -> str | None:
    return self.special_clouds[0] if self.special_clouds else None

  def cloud_taken(self) -> None:
    """The cloud of :meth:`next_cloud` was cast."""
    if self.special_clouds:
      self.special_clouds.pop(0)
