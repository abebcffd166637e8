"""What a policy ONNX file says about itself, and the check that it says all of it (numpy only).

``omnistair loco export`` (:mod:`omnistair.tasks.policy_metadata`) writes one metadata entry per key of
:data:`KEYS`, each a JSON document at full float precision (mjlab's own CSV entries keep 3 decimals,
too few for the action scale and gains). :func:`parse` turns the entries back into a
:class:`PolicySpec` and refuses, with one line naming the key, a file that lacks one or holds a
malformed value. All per-joint lists are in the policy's joint order (:attr:`PolicySpec.joint_names`,
mjlab's natural joint order of the robot entity); the robot's own order is mapped by name.

Observation groups (``deploy.observations``) hold their terms in order, each as mjlab's
``ObservationTermCfg`` is applied with noise off: the term function's value, then ``clip``, then
``scale``, then a history of ``history_length`` frames (oldest first), flattened or not.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from omnistair.errors import InputFileError
from omnistair.grid import GRID, GridSpec

POLICY_FORMAT = "omnistair-policy-onnx/1"

KEYS: dict[str, str] = {
  "deploy.format": f"the string {POLICY_FORMAT!r}",
  "deploy.task": "the mjlab task id the policy was trained on",
  "deploy.joint_names": "joint names in the policy's order (actions, joint observations)",
  "deploy.default_joint_pos": "default pose (rad), the action offset and joint_pos_rel's reference",
  "deploy.action_scale": "per-joint action scale: target = default + scale * action",
  "deploy.action_clip": "action clip (the policy's raw output is clipped to [-c, c] before use), or null",
  "deploy.joint_stiffness": "PD proportional gains (N m / rad)",
  "deploy.joint_damping": "PD derivative gains (N m s / rad)",
  "deploy.joint_effort_limit": "actuator torque limits (N m)",
  "deploy.joint_armature": "reflected rotor inertia per joint (kg m^2), for simulation",
  "deploy.joint_pos_limits": "joint ranges [[lo, hi], ...] (rad)",
  "deploy.observations": "observation groups: terms with function, params, shape, clip, scale, history",
  "deploy.policy_inputs": "ONNX inputs: [{name, groups}], groups concatenated along their last axis",
  "deploy.map_grid": "elevation map grid {nx, ny, resolution, x_min, y_min}",
  "deploy.map_history": "number of map frames the policy takes (oldest first)",
  "deploy.control_dt": "policy period (s)",
  "deploy.physics": "training physics: timestep, decimation, solver settings",
  "deploy.kinematics": "body chains from the base to the sole sites, for the support height",
  "deploy.command": "velocity command name and trained ranges",
}
"""Every metadata key a policy file must hold, with what it holds."""


class PolicyMetadataError(InputFileError):
  """A policy ONNX file lacks a deployment metadata key or holds a malformed value."""


def encode(values: dict[str, Any]) -> dict[str, str]:
  """Metadata entries (JSON strings) of the values of :data:`KEYS`; raises KeyError on a key not in it."""
  unknown = sorted(set(values) - set(KEYS))
  if unknown:
    raise KeyError(f"not policy metadata keys: {unknown}")
  return {k: json.dumps(v, allow_nan=False) for k, v in values.items()}


@dataclass(frozen=True)
class TermSpec:
  """One observation term as mjlab applies it (noise off)."""

  name: str
  func: str
  """Name of the mjlab / omnistair term function (see :data:`omnistair.deploy.observations.TERM_FUNCTIONS`)."""
  params: dict
  shape: tuple[int, ...]
  """Shape of one frame (before history)."""
  clip: tuple[float, float] | None
  scale: float | tuple[float, ...] | None
  history_length: int
  flatten_history_dim: bool

  @property
  def out_shape(self) -> tuple[int, ...]:
    """Shape the term contributes to its group."""
    if self.history_length <= 0:
      return self.shape
    if self.flatten_history_dim:
      return (self.history_length * int(np.prod(self.shape)),)
    return (self.history_length, *self.shape)


@dataclass(frozen=True)
class GroupSpec:
  name: str
  terms: tuple[TermSpec, ...]

  @property
  def out_shape(self) -> tuple[int, ...]:
    """Shape of the group: its terms concatenated along the last axis."""
    shapes = [t.out_shape for t in self.terms]
    lead = shapes[0][:-1]
    return (*lead, sum(s[-1] for s in shapes))


@dataclass(frozen=True)
class PolicySpec:
  """Everything the onboard runtime needs to run a policy, read from its ONNX metadata."""

  task: str
  joint_names: tuple[str, ...]
  default_joint_pos: np.ndarray  # [J]
  action_scale: np.ndarray  # [J]
  action_clip: float | None
  stiffness: np.ndarray  # [J]
  damping: np.ndarray  # [J]
  effort_limit: np.ndarray  # [J]
  armature: np.ndarray  # [J]
  joint_pos_limits: np.ndarray  # [J, 2]
  groups: dict[str, GroupSpec]
  inputs: tuple[tuple[str, tuple[str, ...]], ...]
  """(ONNX input name, observation groups concatenated into it)."""
  map_grid: GridSpec
  map_history: int
  control_dt: float
  physics: dict
  kinematics: dict
  command: dict
  action_offset: np.ndarray | None = None  # [J]
  """Joint target of a zero action; None: the default pose (omnistair's exports; unitree_rl_lab's ``offset``)."""
  target_clip: np.ndarray | None = None  # [J, 2]
  """Joint targets clipped to [lo, hi] after scale and offset (Isaac Lab's action ``clip``), or None."""
  action_joints: tuple[int, ...] | None = None
  """Indices into :attr:`joint_names` of the joints the actions drive, in action order; None: all of them. The
  other joints are held at their default pose with their gains (a policy of fewer joints than the robot)."""

  @property
  def num_joints(self) -> int:
    return len(self.joint_names)

  @property
  def num_actions(self) -> int:
    return self.num_joints if self.action_joints is None else len(self.action_joints)

  def expand_action(self, action: np.ndarray) -> np.ndarray:
    """[num_actions] -> [J]: an action in joint order, zero at the held joints."""
    if self.action_joints is None:
      return np.asarray(action, np.float64)
    out = np.zeros(self.num_joints)
    out[list(self.action_joints)] = action
    return out

  def target_limits(self) -> np.ndarray:
    """[J, 2]: the joint range widened by effort / stiffness (beyond it the PD torque saturates at any
    position in range; mjlab's informational ctrlrange)."""
    delta = self.effort_limit / np.maximum(self.stiffness, 1e-9)
    return np.stack([self.joint_pos_limits[:, 0] - delta, self.joint_pos_limits[:, 1] + delta], axis=-1)


def _load(meta: dict[str, str], key: str, source: str) -> Any:
  if key not in meta:
    raise PolicyMetadataError(f"{source}: no policy metadata key {key!r} ({KEYS[key]}); export the policy "
                              "with `omnistair loco export`")
  try:
    return json.loads(meta[key])
  except json.JSONDecodeError as e:
    raise PolicyMetadataError(f"{source}: metadata {key!r} is not JSON ({e.msg} at char {e.pos})") from e


def _bad(source: str, key: str, what: str) -> PolicyMetadataError:
  return PolicyMetadataError(f"{source}: metadata {key!r}: {what}")


def _floats(meta, key, source, n: int | None, shape_tail: tuple[int, ...] = ()) -> np.ndarray:
  v = _load(meta, key, source)
  try:
    a = np.asarray(v, dtype=np.float64)
  except (TypeError, ValueError) as e:
    raise _bad(source, key, f"not a list of numbers ({e})") from e
  want = ((n,) if n is not None else a.shape[:1]) + shape_tail
  if a.ndim != len(want) or a.shape != want:
    raise _bad(source, key, f"shape {list(a.shape)}, want {list(want)} (one per joint)")
  if not np.isfinite(a).all():
    raise _bad(source, key, "holds a non-finite value")
  return a


def _term(d: Any, where: str, source: str) -> TermSpec:
  key = "deploy.observations"
  if not isinstance(d, dict):
    raise _bad(source, key, f"{where} is not an object")
  need = ("name", "func", "params", "shape", "clip", "scale", "history_length", "flatten_history_dim")
  missing = [k for k in need if k not in d]
  if missing:
    raise _bad(source, key, f"{where} lacks {missing}")
  clip = d["clip"]
  if clip is not None:
    if not (isinstance(clip, list) and len(clip) == 2 and all(isinstance(c, (int, float)) for c in clip)):
      raise _bad(source, key, f"{where}.clip must be [lo, hi] or null, got {clip!r}")
    clip = (float(clip[0]), float(clip[1]))
  scale = d["scale"]
  if isinstance(scale, list):
    scale = tuple(float(s) for s in scale)
  elif scale is not None:
    scale = float(scale)
  try:
    shape = tuple(int(s) for s in d["shape"])
    hist = int(d["history_length"])
  except (TypeError, ValueError) as e:
    raise _bad(source, key, f"{where}: shape / history_length must be integers ({e})") from e
  if not shape or any(s <= 0 for s in shape) or hist < 0:
    raise _bad(source, key, f"{where}: shape {list(shape)} / history {hist} out of range")
  if not isinstance(d["params"], dict):
    raise _bad(source, key, f"{where}.params is not an object")
  return TermSpec(str(d["name"]), str(d["func"]), dict(d["params"]), shape, clip, scale, hist,
                  bool(d["flatten_history_dim"]))


def _groups(meta, source) -> dict[str, GroupSpec]:
  key = "deploy.observations"
  v = _load(meta, key, source)
  if not isinstance(v, dict) or not v:
    raise _bad(source, key, "must be a non-empty object {group: [terms]}")
  out = {}
  for g, terms in v.items():
    if not isinstance(terms, list) or not terms:
      raise _bad(source, key, f"group {g!r} must be a non-empty list of terms")
    specs = tuple(_term(t, f"{g}[{i}]", source) for i, t in enumerate(terms))
    leads = {s.out_shape[:-1] for s in specs}
    if len(leads) != 1:
      raise _bad(source, key, f"group {g!r}: terms of shapes {[list(s.out_shape) for s in specs]} do not "
                 "concatenate along the last axis")
    out[g] = GroupSpec(g, specs)
  return out


def parse(meta: dict[str, str], source: str = "policy") -> PolicySpec:
  """The :class:`PolicySpec` of a policy file's metadata; ``source`` (the file) names it in errors."""
  if "deploy.format" not in meta and {"joint_names", "observation_names", "action_scale"} <= set(meta):
    raise PolicyMetadataError(
      f"{source}: an ONNX of mjlab's own exporter, whose metadata lacks what the robot needs (the observation "
      "terms' functions and shapes, the action clip, torque limits, armature, joint ranges, the physics, the "
      "control period, the command ranges; gains and scales at 3 decimals): export the checkpoint with "
      "`omnistair loco export`")
  fmt = _load(meta, "deploy.format", source)
  if fmt != POLICY_FORMAT:
    raise _bad(source, "deploy.format", f"{fmt!r}, want {POLICY_FORMAT!r}")
  names = _load(meta, "deploy.joint_names", source)
  if not (isinstance(names, list) and names and all(isinstance(n, str) for n in names)):
    raise _bad(source, "deploy.joint_names", "must be a non-empty list of strings")
  if len(set(names)) != len(names):
    raise _bad(source, "deploy.joint_names", "holds a name twice")
  n = len(names)
  clip = _load(meta, "deploy.action_clip", source)
  if clip is not None and not (isinstance(clip, (int, float)) and clip > 0):
    raise _bad(source, "deploy.action_clip", f"must be a positive number or null, got {clip!r}")
  groups = _groups(meta, source)
  inputs_v = _load(meta, "deploy.policy_inputs", source)
  if not isinstance(inputs_v, list) or not inputs_v:
    raise _bad(source, "deploy.policy_inputs", "must be a non-empty list of {name, groups}")
  inputs = []
  for i, d in enumerate(inputs_v):
    if not (isinstance(d, dict) and isinstance(d.get("name"), str) and isinstance(d.get("groups"), list)
            and d["groups"]):
      raise _bad(source, "deploy.policy_inputs", f"entry {i} must be {{name: str, groups: [str]}}")
    unknown = [g for g in d["groups"] if g not in groups]
    if unknown:
      raise _bad(source, "deploy.policy_inputs", f"input {d['name']!r} takes unknown groups {unknown}")
    inputs.append((d["name"], tuple(d["groups"])))
  grid_v = _load(meta, "deploy.map_grid", source)
  try:
    grid = GridSpec(int(grid_v["nx"]), int(grid_v["ny"]), float(grid_v["resolution"]), float(grid_v["x_min"]),
                    float(grid_v["y_min"]))
  except (TypeError, KeyError, ValueError) as e:
    raise _bad(source, "deploy.map_grid", f"must hold nx, ny, resolution, x_min, y_min ({e!r})") from e
  if grid != GRID:
    raise _bad(source, "deploy.map_grid", f"{grid} differs from omnistair.grid.GRID {GRID} (the perception grid)")
  hist = _load(meta, "deploy.map_history", source)
  if not (isinstance(hist, int) and hist >= 1):
    raise _bad(source, "deploy.map_history", f"must be an integer >= 1, got {hist!r}")
  dt = _load(meta, "deploy.control_dt", source)
  if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
    raise _bad(source, "deploy.control_dt", f"must be a positive number of seconds, got {dt!r}")
  physics = _load(meta, "deploy.physics", source)
  if not (isinstance(physics, dict) and {"timestep", "decimation"} <= set(physics)):
    raise _bad(source, "deploy.physics", "must be an object with at least timestep and decimation")
  kin = _load(meta, "deploy.kinematics", source)
  if not (isinstance(kin, dict) and isinstance(kin.get("sites"), dict) and kin["sites"]):
    raise _bad(source, "deploy.kinematics", "must be an object {root, sites: {site: [links]}}")
  command = _load(meta, "deploy.command", source)
  if not (isinstance(command, dict) and isinstance(command.get("name"), str)
          and isinstance(command.get("ranges"), dict)):
    raise _bad(source, "deploy.command", "must be an object {name, ranges}")
  task = _load(meta, "deploy.task", source)
  return PolicySpec(
    task=str(task), joint_names=tuple(names),
    default_joint_pos=_floats(meta, "deploy.default_joint_pos", source, n),
    action_scale=_floats(meta, "deploy.action_scale", source, n),
    action_clip=None if clip is None else float(clip),
    stiffness=_floats(meta, "deploy.joint_stiffness", source, n),
    damping=_floats(meta, "deploy.joint_damping", source, n),
    effort_limit=_floats(meta, "deploy.joint_effort_limit", source, n),
    armature=_floats(meta, "deploy.joint_armature", source, n),
    joint_pos_limits=_floats(meta, "deploy.joint_pos_limits", source, n, (2,)),
    groups=groups, inputs=tuple(inputs), map_grid=grid, map_history=hist, control_dt=float(dt),
    physics=dict(physics), kinematics=dict(kin), command=dict(command))
