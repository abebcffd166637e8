"""The supervisor: which joint command the controller sends, and why (a state machine, numpy-free).

::

  wait ──state──> damping ──stand()──> ramp ──ramp_s──> hold ──walk()──> policy <──> policy_halt
                     ^                                                     │  map > map_lost_s
                     └──────────── any fault, stand_s after ── stand <─────┘

* ``wait``: no robot state yet; nothing is sent.
* ``damping``: zero stiffness, ``damping_kd`` on every joint (also the state every fault leads to).
* ``ramp``: PD from the pose at the ramp's start to the default pose, linear over ``ramp_s``.
* ``hold``: PD at the default pose.
* ``policy``: the policy's targets; ``policy_halt``: the same with a zero velocity command, while the
  map is older than ``map_stale_s`` (back to ``policy`` when it is fresh again).
* ``stand``: the map is older than ``map_lost_s``: PD at the default pose for ``stand_s``, then damping.

Faults (thresholds in :class:`SupervisorCfg`), each sends the robot to ``damping`` from any active
state (``ramp``, ``hold``, ``policy``, ``policy_halt``, ``stand``): robot state older than
``state_timeout_s``; body tilt beyond ``max_tilt``; NaN or inf in any input (robot state, odometry,
map) or in the policy's action; a joint target outside its limits. Odometry older than
``odom_timeout_s`` is a fault while the policy runs (ramp and hold do not need it). Every
transition is recorded (:attr:`Supervisor.transitions`) and logged with its cause.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

log = logging.getLogger("omnistair.deploy")

WAIT, DAMPING, RAMP, HOLD, POLICY, POLICY_HALT, STAND = (
  "wait", "damping", "ramp", "hold", "policy", "policy_halt", "stand")
MODES = (WAIT, DAMPING, RAMP, HOLD, POLICY, POLICY_HALT, STAND)
ACTIVE = (RAMP, HOLD, POLICY, POLICY_HALT, STAND)
"""Modes that command stiffness (a fault leaves them for damping)."""
WALKING = (POLICY, POLICY_HALT)


@dataclass(frozen=True)
class SupervisorCfg:
  """Every threshold of the supervisor."""

  state_timeout_s: float = 0.020
  """Robot state older than this is a fault (one 50 Hz tick)."""
  odom_timeout_s: float = 0.100
  """Odometry older than this is a fault while the policy runs."""
  map_stale_s: float = 0.300
  """Map (its newest fused cloud) older than this: the policy walks on with a zero velocity command."""
  map_lost_s: float = 1.0
  """Map older than this: stand at the default pose, then damping."""
  stand_s: float = 2.0
  """How long the robot stands before damping when the map is lost (s)."""
  max_tilt: float = math.radians(50.0)
  """Angle between the base z axis and the vertical beyond which the robot is falling (rad)."""
  ramp_s: float = 2.5
  """Duration of the ramp to the default pose (s)."""
  damping_kd: float = 3.0
  """Joint damping in the damping mode (N m s / rad)."""


@dataclass(frozen=True)
class Transition:
  t: float
  src: str
  dst: str
  cause: str


@dataclass
class Health:
  """What the supervisor checks at one tick (ages in seconds, None when never received)."""

  state_age: float | None
  odom_age: float | None = None
  map_age: float | None = None
  tilt: float = 0.0
  nonfinite: str | None = None
  """Which input holds NaN / inf, if any."""
  target_violation: str | None = None
  """Which joint target is outside its limits, if any."""


@dataclass
class Supervisor:
  cfg: SupervisorCfg = field(default_factory=SupervisorCfg)
  mode: str = WAIT
  since: float = 0.0
  """Time the current mode was entered."""
  transitions: list[Transition] = field(default_factory=list)
  faults: dict[str, int] = field(default_factory=dict)

  def _go(self, t: float, dst: str, cause: str) -> None:
    if dst == self.mode:
      return
    tr = Transition(float(t), self.mode, dst, cause)
    self.transitions.append(tr)
    log.info("t=%.3f %s -> %s: %s", tr.t, tr.src, tr.dst, tr.cause)
    self.mode, self.since = dst, float(t)

  def _fault(self, t: float, kind: str, cause: str) -> None:
    self.faults[kind] = self.faults.get(kind, 0) + 1
    self._go(t, DAMPING, f"fault {kind}: {cause}")

  # ------------------------------------------------------------------ operator requests
  def stand(self, t: float) -> bool:
    """Operator: from damping, ramp to the default pose. Returns whether it was taken."""
    if self.mode != DAMPING:
      return False
    self._go(t, RAMP, "stand requested")
    return True

  def walk(self, t: float, health: Health) -> bool:
    """Operator: from hold, hand over to the policy (refused, and logged, without fresh odometry and map)."""
    if self.mode != HOLD:
      return False
    c = self.cfg
    if health.odom_age is None or health.odom_age > c.odom_timeout_s:
      log.info("t=%.3f walk refused: no fresh odometry (age %s)", t, health.odom_age)
      return False
    if health.map_age is None or health.map_age > c.map_stale_s:
      log.info("t=%.3f walk refused: no fresh map (age %s)", t, health.map_age)
      return False
    self._go(t, POLICY, "walk requested")
    return True

  def damp(self, t: float, cause: str = "damping requested") -> None:
    """Operator (or the caller): damping now."""
    if self.mode != WAIT:
      self._go(t, DAMPING, cause)

  # ------------------------------------------------------------------ per tick
  def ramp_fraction(self, t: float) -> float:
    """Progress of the ramp in [0, 1]."""
    return min(1.0, max(0.0, (t - self.since) / self.cfg.ramp_s)) if self.cfg.ramp_s > 0 else 1.0

  def update(self, t: float, h: Health) -> str:
    """Checks of one tick (before the command is sent); returns the mode to command."""
    c = self.cfg
    fresh_state = h.state_age is not None and h.state_age <= c.state_timeout_s
    if self.mode == WAIT:
      if fresh_state and h.nonfinite is None:
        self._go(t, DAMPING, "robot state received")
      return self.mode
    if self.mode not in ACTIVE:
      return self.mode
    if h.state_age is None or h.state_age > c.state_timeout_s:
      age = "never received" if h.state_age is None else f"{h.state_age * 1e3:.1f} ms old"
      self._fault(t, "state_stale", f"robot state {age} "
                  f"(limit {c.state_timeout_s * 1e3:.0f} ms)")
    elif h.nonfinite is not None:
      self._fault(t, "nonfinite", f"NaN/inf in {h.nonfinite}")
    elif not (h.tilt <= c.max_tilt):
      self._fault(t, "tilt", f"body tilt {math.degrees(h.tilt):.1f} deg (limit {math.degrees(c.max_tilt):.1f})")
    elif h.target_violation is not None:
      self._fault(t, "joint_target", h.target_violation)
    elif self.mode in WALKING and (h.odom_age is None or h.odom_age > c.odom_timeout_s):
      age = "never received" if h.odom_age is None else f"{h.odom_age * 1e3:.0f} ms old"
      self._fault(t, "odom_stale", f"odometry {age} "
                  f"(limit {c.odom_timeout_s * 1e3:.0f} ms)")
    elif self.mode in WALKING and (h.map_age is None or h.map_age > c.map_lost_s):
      self._go(t, STAND, f"map {'never received' if h.map_age is None else f'{h.map_age:.2f} s old'} "
               f"(limit {c.map_lost_s:.2f} s): stand, then damping")
    elif self.mode == POLICY and h.map_age > c.map_stale_s:
      self._go(t, POLICY_HALT, f"map {h.map_age:.2f} s old (limit {c.map_stale_s:.2f} s): zero velocity command")
    elif self.mode == POLICY_HALT and h.map_age <= c.map_stale_s:
      self._go(t, POLICY, f"map fresh again ({h.map_age:.2f} s old)")
    elif self.mode == RAMP and t - self.since >= c.ramp_s:
      self._go(t, HOLD, f"ramp done ({c.ramp_s:.1f} s)")
    elif self.mode == STAND and t - self.since >= c.stand_s:
      self._go(t, DAMPING, f"stood {c.stand_s:.1f} s without a map")
    return self.mode
