"""A kinematically driven G1: set base pose and joint angles, read soles and the Mid-360 pose."""

from __future__ import annotations

import math

import mujoco
import numpy as np

DEFAULT_JOINT_POS: dict[str, float] = {
  "left_hip_pitch_joint": -0.1, "right_hip_pitch_joint": -0.1,
  "left_knee_joint": 0.3, "right_knee_joint": 0.3,
  "left_ankle_pitch_joint": -0.2, "right_ankle_pitch_joint": -0.2,
  "left_shoulder_pitch_joint": 0.2, "right_shoulder_pitch_joint": 0.2,
  "left_shoulder_roll_joint": 0.2, "right_shoulder_roll_joint": -0.2,
  "left_elbow_joint": 1.28, "right_elbow_joint": 1.28,
}
"""Standing pose (mjlab's G1 HOME keyframe); joints not listed are 0."""

# Sagittal leg geometry of g1.xml (m): with all leg joints at 0 the knee lies straight below the
# hip-pitch axis and the ankle-pitch axis straight below the knee; the sole site is below the ankle.
HIP_PITCH_BELOW_PELVIS = 0.1027
THIGH = 0.3361  # hip-pitch axis -> knee axis
SHANK = 0.3000  # knee axis -> ankle-pitch axis
ANKLE_TO_SOLE = 0.0546  # ankle-pitch axis -> sole (site left_foot / right_foot)
GAIT_LEG_HEIGHT = 0.60
"""Default hip-pitch-axis to ankle-axis height of the stance leg in :func:`gait_joint_pos` (m)."""


def gait_base_height(leg_height: float = GAIT_LEG_HEIGHT) -> float:
  """Pelvis height above the stance sole for :func:`gait_joint_pos` on flat ground (m)."""
  return HIP_PITCH_BELOW_PELVIS + leg_height + ANKLE_TO_SOLE


def _leg_ik(x: float, z: float, lateral: float) -> tuple[float, float, float, float, float]:
  """Hip pitch, knee, ankle pitch, hip roll, ankle roll putting the ankle at (x, -z) below the hip, foot flat."""
  d = min(math.hypot(x, z), THIGH + SHANK - 1e-4)
  cos_knee = (d * d - THIGH * THIGH - SHANK * SHANK) / (2 * THIGH * SHANK)
  knee = math.acos(max(-1.0, min(1.0, cos_knee)))
  alpha = math.atan2(-x, z)  # leg direction from straight down (positive = foot behind)
  gamma = math.atan2(SHANK * math.sin(knee), THIGH + SHANK * math.cos(knee))
  hip = alpha - gamma
  roll = math.atan2(lateral, z)
  return hip, knee, -(hip + knee), roll, -roll


def gait_joint_pos(phase: float, stride: float = 0.25, lift: float = 0.08, lateral: float = 0.0,
                   leg_height: float = GAIT_LEG_HEIGHT, arm_swing: float = 0.3) -> dict[str, float]:
  """Joint angles of a walking cycle at ``phase`` (cycles, wraps): left swings in [0, 0.5), right in [0.5, 1)."""
  # stride: foot travel relative to the hip per half cycle (m, negative walks backward); lateral: the
  # same sideways (m, positive = left); lift: swing-foot clearance (m). Feet stay flat; the stance
  # sole is gait_base_height(leg_height) below the pelvis.
  out = dict(DEFAULT_JOINT_POS)
  for side, offset in (("left", 0.0), ("right", 0.5)):
    s = (phase + offset) % 1.0
    if s < 0.5:  # swing: from back to front along a cosine, lifted by a sine
      w = s / 0.5
      k = 0.5 - 0.5 * math.cos(math.pi * w)  # 0 -> 1
      fx, fy = -stride / 2 + stride * k, -lateral / 2 + lateral * k
      fz = leg_height - lift * math.sin(math.pi * w)
    else:  # stance: the foot moves back linearly under the hip
      w = (s - 0.5) / 0.5
      fx, fy = stride / 2 - stride * w, lateral / 2 - lateral * w
      fz = leg_height
    hip, knee, ankle, roll, aroll = _leg_ik(fx, fz, fy)
    out[f"{side}_hip_pitch_joint"] = hip
    out[f"{side}_knee_joint"] = knee
    out[f"{side}_ankle_pitch_joint"] = ankle
    out[f"{side}_hip_roll_joint"] = roll
    out[f"{side}_ankle_roll_joint"] = aroll
    # Arms swing opposite to the leg on the same side.
    swing = math.sin(2 * math.pi * (s - 0.25)) * math.copysign(1.0, stride) if stride != 0.0 else 0.0
    out[f"{side}_shoulder_pitch_joint"] = DEFAULT_JOINT_POS[f"{side}_shoulder_pitch_joint"] + arm_swing * swing
  return out


class KinematicG1:
  """Holds an MjData of a :func:`omnistair.sim.scene.build_scene` model and poses it kinematically."""

  def __init__(self, model: mujoco.MjModel):
    self.model = model
    self.data = mujoco.MjData(model)
    self._joint_qadr: dict[str, int] = {}
    for j in range(model.njnt):
      if model.jnt_type[j] in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
        self._joint_qadr[mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)] = int(model.jnt_qposadr[j])
    free = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
    if not free:
      raise ValueError("KinematicG1: the model has no free joint")
    self._free_qadr = int(model.jnt_qposadr[free[0]])
    self._sole_sites = np.array([model.site("left_foot").id, model.site("right_foot").id])
    self._sensor_site = model.site("mid360").id
    self.set_state(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), None)
    self.place_on_ground(0.0)

  @property
  def joint_names(self) -> list[str]:
    return list(self._joint_qadr)

  def set_state(self, base_pos: np.ndarray, base_quat: np.ndarray,
                joint_pos: dict[str, float] | None = None) -> None:
    """Set the pelvis pose (pos [3], quat [4] wxyz) and joints (missing: DEFAULT_JOINT_POS or 0), then FK."""
    qpos = self.data.qpos
    a = self._free_qadr
    qpos[a:a + 3] = np.asarray(base_pos, dtype=np.float64)
    q = np.asarray(base_quat, dtype=np.float64)
    qpos[a + 3:a + 7] = q / np.linalg.norm(q)
    values = dict(DEFAULT_JOINT_POS)
    if joint_pos is not None:
      unknown = set(joint_pos) - set(self._joint_qadr)
      if unknown:
        raise KeyError(f"unknown joints: {sorted(unknown)}")
      values.update(joint_pos)
    for name, adr in self._joint_qadr.items():
      qpos[adr] = values.get(name, 0.0)
    mujoco.mj_kinematics(self.model, self.data)

  def place_on_ground(self, support_z: float = 0.0) -> None:
    """Shift the base vertically so that the lower sole is at ``support_z``, then FK."""
    dz = support_z - float(self.data.site_xpos[self._sole_sites, 2].min())
    self.data.qpos[self._free_qadr + 2] += dz
    mujoco.mj_kinematics(self.model, self.data)

  def base_pose(self) -> tuple[np.ndarray, np.ndarray]:
    """(pos [3], quat [4] wxyz) of the pelvis."""
    a = self._free_qadr
    return self.data.qpos[a:a + 3].copy(), self.data.qpos[a + 3:a + 7].copy()

  def sole_positions(self) -> np.ndarray:
    """World positions of the left and right sole (sites ``left_foot`` / ``right_foot``), [2, 3]."""
    return self.data.site_xpos[self._sole_sites].copy()

  def sensor_pose(self) -> tuple[np.ndarray, np.ndarray]:
    """World (pos [3], mat [3, 3]) of the ``mid360`` site."""
    return self.data.site_xpos[self._sensor_site].copy(), self.data.site_xmat[self._sensor_site].reshape(3, 3).copy()
