"""Hazardous footsteps in plain MuJoCo (numpy): the rule of ``loco eval`` for one simulated G1.

A footstep is a touchdown: a foot (the geoms of its ankle-roll subtree) touches terrain at a control
tick after not touching it at the previous one. It is hazardous when the foot touched a steep face
(a contact normal with |n_z| < ``riser_normal_z``, i.e. steeper than 60 deg) during the swing that
ended with it or at the touchdown (riser collision), or when more than ``unsupported_limit`` of the
sole's 7 x 3 sample points have no terrain within ``support_tol`` below them (edge landing). The
thresholds are :class:`SoleRule`, which `loco eval` uses too (``tasks.safety.SoleCfg`` is this class).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from omnistair.terrain.heights import height_at
from omnistair.terrain.spec import TerrainSpec

FOOT_BODIES = ("left_ankle_roll_link", "right_ankle_roll_link")
FOOT_SITES = ("left_foot", "right_foot")


@dataclass(frozen=True)
class SoleRule:
  """The G1 sole as a rectangle around the ``*_foot`` site (from the foot capsules of g1.xml) and
  the hazard thresholds: one definition for `loco eval` (torch) and `deploy eval` (numpy)."""

  half_length: float = 0.10
  half_width: float = 0.035
  nx: int = 7
  ny: int = 3
  support_tol: float = 0.02
  """A sole point is supported when terrain lies within this distance (m) below it."""
  unsupported_limit: float = 0.5
  """Edge landing: more than this fraction of the sole is unsupported."""
  riser_normal_z: float = 0.5
  """Riser collision: a foot-terrain contact normal with |n_z| below this (face steeper than 60 deg)."""


def sole_points(site_pos: np.ndarray, site_yaw: float, rule: SoleRule) -> np.ndarray:
  """World XY of the sole sample points around a foot site; [3], yaw -> [S, 2]."""
  xs = np.linspace(-rule.half_length, rule.half_length, rule.nx)
  ys = np.linspace(-rule.half_width, rule.half_width, rule.ny)
  lx, ly = (a.reshape(-1) for a in np.meshgrid(xs, ys, indexing="ij"))
  c, s = np.cos(site_yaw), np.sin(site_yaw)
  return np.stack([site_pos[0] + c * lx - s * ly, site_pos[1] + s * lx + c * ly], axis=-1)


@dataclass
class FootstepCounter:
  """Counts footsteps and hazardous ones of the two feet of one robot, tick by tick."""

  model: mujoco.MjModel
  terrain: TerrainSpec
  rule: SoleRule = field(default_factory=SoleRule)

  def __post_init__(self):
    m = self.model
    feet = [m.body(b).id for b in FOOT_BODIES]
    # body -> foot index for every body in a foot's subtree
    self._foot_of_body = np.full(m.nbody, -1)
    for b in range(m.nbody):
      a = b
      while a > 0:
        if a in feet:
          self._foot_of_body[b] = feet.index(a)
          break
        a = int(m.body_parentid[a])
    self._sites = [m.site(s).id for s in FOOT_SITES]
    self._in_contact = np.zeros(2, bool)
    self._swing_riser = np.zeros(2, bool)
    self.steps = np.zeros(2, int)
    self.riser = np.zeros(2, int)
    self.edge = np.zeros(2, int)
    self.hazards = np.zeros(2, int)

  def _contacts(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
    """(foot touches terrain [2], foot touches a steep face [2]) now."""
    m = self.model
    found, steep = np.zeros(2, bool), np.zeros(2, bool)
    for i in range(data.ncon):
      c = data.contact[i]
      b1, b2 = int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])
      if b1 == 0 and self._foot_of_body[b2] >= 0:
        f = self._foot_of_body[b2]
      elif b2 == 0 and self._foot_of_body[b1] >= 0:
        f = self._foot_of_body[b1]
      else:
        continue
      found[f] = True
      steep[f] |= abs(c.frame[2]) < self.rule.riser_normal_z
    return found, steep

  def update(self, data: mujoco.MjData, counting: bool) -> None:
    """One control tick; footsteps are counted while ``counting``."""
    found, steep = self._contacts(data)
    if counting:
      self._swing_riser |= steep
    touchdown = found & ~self._in_contact
    self._in_contact = found
    for f in np.flatnonzero(touchdown & counting):
      sid = self._sites[f]
      pos = data.site_xpos[sid]
      mat = data.site_xmat[sid].reshape(3, 3)
      pts = sole_points(pos, float(np.arctan2(mat[1, 0], mat[0, 0])), self.rule)
      ground = height_at(self.terrain, pts[:, 0], pts[:, 1])
      unsupported = float(np.mean(ground < pos[2] - self.rule.support_tol))
      edge = unsupported > self.rule.unsupported_limit
      colli = bool(self._swing_riser[f])
      self.steps[f] += 1
      self.riser[f] += int(colli)
      self.edge[f] += int(edge)
      self.hazards[f] += int(colli or edge)
    self._swing_riser[touchdown] = False
