"""What ``deploy run`` is asked to do: run time, operator requests, velocity command, limits (:class:`OnboardCfg`)."""

from __future__ import annotations

from dataclasses import dataclass, field

from omnistair.deploy.supervisor import SupervisorCfg


@dataclass(frozen=True)
class OnboardCfg:
  seconds: float | None = None
  """Run time (s) from the start of the loop; None: until interrupted."""
  stand_at: float | None = None
  """Stand request this many seconds after the first robot state (None: the remote's start key)."""
  walk_at: float | None = None
  """Walk request this many seconds after the first robot state, retried each tick (None: the remote's A key)."""
  command: str = "script"
  """Velocity command: 'script' (``velocity``) or 'remote' (the remote's sticks scaled to the trained ranges)."""
  velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
  max_cloud_points: int = 200_000
  """Clouds with more points are refused and counted (the Mid-360 gives ~20k per 10 Hz frame)."""
  writer_hz: float = 500.0
  discovery_s: float = 1.0
  """How long to listen for another rt/lowcmd publisher before the first command."""
  damping_s: float = 0.5
  """Damping sent for this long at the end, before the writer stops."""
  supervisor: SupervisorCfg = field(default_factory=SupervisorCfg)
  switch_interval_s: float = 0.0005
  """Python's thread switch interval while running (the 500 Hz writer must get the GIL in time)."""
