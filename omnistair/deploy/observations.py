"""The policy's observations assembled per term exactly as mjlab's ObservationManager does (noise off).

Per term: the term function's value, then ``clip``, then ``scale``, then the history buffer of
``history_length`` frames, oldest first (mjlab's ``CircularBuffer``): after :meth:`reset` the first
frame fills every slot. Groups concatenate their terms along the last axis. Computation is float64,
each term is cast to float32 (mjlab's dtype) after clip and scale.

The term functions (:data:`TERM_FUNCTIONS`) are the onboard readings of the functions the tasks use:

===================== =====================================================================
``builtin_sensor``    ``robot/imu_ang_vel``: the gyro (base angular velocity, base frame)
``projected_gravity`` gravity (0, 0, -1) in the base frame, from the IMU orientation
``generated_commands`` the velocity command (vx, vy, wz)
``joint_pos_rel``     joint positions minus the default pose (``biased``: the encoders are what they are);
                      ``params.joint_ids``: only these joints
``joint_vel_rel``     joint velocities (``params.joint_ids`` likewise)
``last_action``       the previous raw action (0 after reset)
``height_map``        the 28 x 20 elevation map in the foot frame, clamped to ``params.clip``
===================== =====================================================================
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from omnistair.deploy.metadata import GroupSpec, PolicyMetadataError, PolicySpec, TermSpec
from omnistair.perception.frames import quat_to_mat


@dataclass
class ObservationInputs:
  """What one observation is computed from (joint arrays in the policy's order)."""

  joint_pos: np.ndarray  # [J]
  joint_vel: np.ndarray  # [J]
  base_quat: np.ndarray  # [4] (w, x, y, z)
  gyro: np.ndarray  # [3]
  command: np.ndarray  # [3]
  last_action: np.ndarray  # [J]
  height_map: np.ndarray | None = None  # [NX, NY] metres in the foot frame


def _builtin_sensor(x: ObservationInputs, spec: PolicySpec, params: dict) -> np.ndarray:
  return np.asarray(x.gyro, np.float64)


def _projected_gravity(x: ObservationInputs, spec: PolicySpec, params: dict) -> np.ndarray:
  return quat_to_mat(x.base_quat).T @ np.array([0.0, 0.0, -1.0])


def _command(x: ObservationInputs, spec: PolicySpec, params: dict) -> np.ndarray:
  return np.asarray(x.command, np.float64)


def _joints(v: np.ndarray, params: dict) -> np.ndarray:
  """The joints a term observes: ``params.joint_ids`` (indices into the policy's joints) or all."""
  ids = params.get("joint_ids")
  return v if ids is None else v[list(ids)]


def _joint_pos_rel(x: ObservationInputs, spec: PolicySpec, params: dict) -> np.ndarray:
  return _joints(np.asarray(x.joint_pos, np.float64) - spec.default_joint_pos, params)


def _joint_vel_rel(x: ObservationInputs, spec: PolicySpec, params: dict) -> np.ndarray:
  return _joints(np.asarray(x.joint_vel, np.float64), params)


def _last_action(x: ObservationInputs, spec: PolicySpec, params: dict) -> np.ndarray:
  return np.asarray(x.last_action, np.float64)


def _height_map(x: ObservationInputs, spec: PolicySpec, params: dict) -> np.ndarray:
  lo, hi = params.get("clip", (-1.0, 1.0))
  return np.clip(np.asarray(x.height_map, np.float64), lo, hi)


TERM_FUNCTIONS: dict[str, Callable[[ObservationInputs, PolicySpec, dict], np.ndarray]] = {
  "builtin_sensor": _builtin_sensor,
  "projected_gravity": _projected_gravity,
  "generated_commands": _command,
  "joint_pos_rel": _joint_pos_rel,
  "joint_vel_rel": _joint_vel_rel,
  "last_action": _last_action,
  "height_map": _height_map,
}
"""Onboard readings of the term functions a policy may use, by function name."""

SENSORS = {"robot/imu_ang_vel": "the gyro"}
"""``builtin_sensor`` names the robot provides."""


def _expected_shape(t: TermSpec, spec: PolicySpec) -> tuple[int, ...]:
  ids = t.params.get("joint_ids")
  j = spec.num_joints if ids is None else len(ids)
  return {"builtin_sensor": (3,), "projected_gravity": (3,), "generated_commands": (3,), "joint_pos_rel": (j,),
          "joint_vel_rel": (j,), "last_action": (spec.num_actions,), "height_map": spec.map_grid.shape}[t.func]


def check_terms(spec: PolicySpec, source: str = "policy") -> None:
  """Raise PolicyMetadataError unless every term of every policy input is one the robot can compute."""
  used = {g for _, gs in spec.inputs for g in gs}
  for g in used:
    for t in spec.groups[g].terms:
      where = f"{source}: observation term {g}/{t.name}"
      if t.func not in TERM_FUNCTIONS:
        raise PolicyMetadataError(f"{where}: function {t.func!r} has no onboard reading (known: "
                                  f"{sorted(TERM_FUNCTIONS)})")
      if t.func == "builtin_sensor" and t.params.get("sensor_name") not in SENSORS:
        raise PolicyMetadataError(f"{where}: sensor {t.params.get('sensor_name')!r} is not on the robot "
                                  f"(known: {sorted(SENSORS)})")
      if t.func == "last_action" and t.params.get("action_name") is not None:
        raise PolicyMetadataError(f"{where}: last_action of one action term is not supported")
      want = _expected_shape(t, spec)
      if t.shape != want:
        raise PolicyMetadataError(f"{where}: shape {list(t.shape)}, the robot gives {list(want)}")
      if t.scale is not None and not isinstance(t.scale, float) and len(t.scale) not in (1, t.shape[-1]):
        raise PolicyMetadataError(f"{where}: scale of length {len(t.scale)} does not fit shape {list(t.shape)}")


class _History:
  """mjlab's CircularBuffer for one term: the first frame after a reset fills every slot."""

  def __init__(self, length: int, shape: tuple[int, ...]):
    self.buf = np.zeros((length, *shape), np.float32)
    self.filled = False

  def append(self, frame: np.ndarray) -> np.ndarray:
    if not self.filled:
      self.buf[:] = frame
      self.filled = True
    else:
      self.buf[:-1] = self.buf[1:]
      self.buf[-1] = frame
    return self.buf


class ObservationAssembler:
  """Computes the policy's observation groups from :class:`ObservationInputs`, one call per policy step."""

  def __init__(self, spec: PolicySpec, groups: tuple[str, ...] | None = None):
    self.spec = spec
    self.groups: tuple[GroupSpec, ...] = tuple(spec.groups[g] for g in (groups or tuple(spec.groups)))
    self._hist = {(g.name, t.name): _History(t.history_length, t.shape)
                  for g in self.groups for t in g.terms if t.history_length > 0}

  def reset(self) -> None:
    """Forget the history: the next frame fills it."""
    for h in self._hist.values():
      h.filled = False

  def term_frame(self, t: TermSpec, x: ObservationInputs) -> np.ndarray:
    """One frame of a term: its function's value, clipped, then scaled; float32."""
    v = TERM_FUNCTIONS[t.func](x, self.spec, t.params)
    if t.clip is not None:
      v = np.clip(v, t.clip[0], t.clip[1])
    if t.scale is not None:
      v = v * np.asarray(t.scale, np.float64)
    return v.astype(np.float32)

  def compute(self, x: ObservationInputs) -> dict[str, np.ndarray]:
    """Every group's observation (float32, without a batch axis); advances the histories."""
    out = {}
    for g in self.groups:
      parts = []
      for t in g.terms:
        v = self.term_frame(t, x)
        if t.history_length > 0:
          buf = self._hist[(g.name, t.name)].append(v)
          v = buf.reshape(-1) if t.flatten_history_dim else buf.copy()
        parts.append(v)
      out[g.name] = np.concatenate(parts, axis=-1)
    return out
