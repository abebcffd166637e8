"""Site positions from joint angles (numpy): the soles under the base, for the foot frame's support z.

The chains come from the policy's ``deploy.kinematics`` metadata (the compiled MuJoCo model of the
training task): per site, the bodies from the base (root body) down to the site's body, each with its
offset in the parent (``pos``, ``quat`` w x y z) and at most one hinge joint (``joint``, its anchor
``joint_pos`` and ``axis`` in the body frame), then the site's offset in the last body. The forward
kinematics is MuJoCo's own (``mj_kinematics``), in float64.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from omnistair.deploy.metadata import PolicyMetadataError
from omnistair.perception.frames import quat_to_mat


def axis_angle_mat(axis: np.ndarray, angle: float) -> np.ndarray:
  """Rotation matrix of ``angle`` (rad) about the unit ``axis`` [3] (Rodrigues)."""
  x, y, z = axis
  c, s = np.cos(angle), np.sin(angle)
  t = 1.0 - c
  return np.array([[t * x * x + c, t * x * y - s * z, t * x * z + s * y],
                   [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
                   [t * x * z - s * y, t * y * z + s * x, t * z * z + c]])


@dataclass(frozen=True)
class _Link:
  pos: np.ndarray  # [3] in the parent body
  mat: np.ndarray  # [3, 3] in the parent body
  joint: int  # index into the joint vector, -1 for none
  anchor: np.ndarray  # [3] joint anchor in this body
  axis: np.ndarray  # [3] unit joint axis in this body


class SiteKinematics:
  """Positions of named sites in the root body frame from the joint vector (the policy's order)."""

  def __init__(self, kinematics: dict, joint_names: tuple[str, ...], source: str = "policy"):
    index = {n: i for i, n in enumerate(joint_names)}
    self.root = str(kinematics.get("root", ""))
    self.sites: tuple[str, ...] = tuple(kinematics["sites"])
    self._chains: list[tuple[list[_Link], np.ndarray, np.ndarray]] = []
    for site, d in kinematics["sites"].items():
      try:
        links = []
        for ln in d["links"]:
          j = ln.get("joint")
          if j is not None and j not in index:
            raise PolicyMetadataError(f"{source}: metadata 'deploy.kinematics': joint {j!r} of site {site!r} "
                                      "is not in deploy.joint_names")
          axis = np.asarray(ln.get("axis", (0.0, 0.0, 1.0)), np.float64)
          links.append(_Link(np.asarray(ln["pos"], np.float64), quat_to_mat(np.asarray(ln["quat"], np.float64)),
                             -1 if j is None else index[j],
                             np.asarray(ln.get("joint_pos", (0.0, 0.0, 0.0)), np.float64),
                             axis / np.linalg.norm(axis)))
        self._chains.append((links, np.asarray(d["site_pos"], np.float64),
                             quat_to_mat(np.asarray(d["site_quat"], np.float64))))
      except (KeyError, TypeError, ValueError) as e:
        raise PolicyMetadataError(f"{source}: metadata 'deploy.kinematics': site {site!r} malformed ({e!r})") from e

  def site_positions(self, joint_pos: np.ndarray) -> np.ndarray:
    """Site positions [S, 3] in the root body frame for joint angles [J] (policy order)."""
    out = np.empty((len(self._chains), 3))
    for k, (links, site_pos, _) in enumerate(self._chains):
      p, r = np.zeros(3), np.eye(3)
      for ln in links:
        p = p + r @ ln.pos
        r = r @ ln.mat
        if ln.joint >= 0:
          anchor = p + r @ ln.anchor
          r = r @ axis_angle_mat(ln.axis, float(joint_pos[ln.joint]))
          p = anchor - r @ ln.anchor
      out[k] = p + r @ site_pos
    return out

  def lowest_site_z(self, base_pos: np.ndarray, base_quat: np.ndarray, joint_pos: np.ndarray) -> float:
    """z of the lowest site in the frame the base pose (pos [3], quat [4] w x y z) is given in."""
    world = self.site_positions(joint_pos) @ quat_to_mat(base_quat).T + np.asarray(base_pos, np.float64)
    return float(world[:, 2].min())
