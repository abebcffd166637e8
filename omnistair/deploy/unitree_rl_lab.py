"""A policy folder in unitree_rl_lab's layout read into the :class:`~omnistair.deploy.metadata.PolicySpec` the
runtime uses for omnistair's own exports (numpy and PyYAML only).

unitree_rl_lab (Unitree's Isaac Lab tasks) exports a policy as a folder::

  exported/policy.onnx   input ``obs`` [1, N], output ``actions`` [1, J]; no metadata
  params/deploy.yaml     joints, gains, default pose, action and observation terms, command ranges, step_dt

as Unitree's own C++ deploy reads it: policy joint i drives SDK motor ``joint_ids_map[i]`` (the G1's
``rt/lowcmd`` order, which is the MJCF's joint order); ``stiffness`` / ``damping`` are per SDK motor;
``default_joint_pos`` and the action's ``scale`` / ``offset`` / ``clip`` per policy joint (joint target =
action * scale + offset, then clipped to ``clip`` when given); the observation terms are Isaac Lab's, in
order, each with its own ``scale``, ``clip`` and ``history_length`` (history oldest first, concatenated per
term, filled with the first frame on reset). A policy of fewer joints than the G1 (Unitree's 23-DoF policies)
holds the motors it does not drive at 0 rad, with the YAML's gain for that motor where it gives one per motor,
else the stair task's (the robot description's ``stiffness`` / ``damping``).

What the YAML does not say about the robot -- torque limits, armature, joint ranges, the physics the
sim2sim runs and the sole kinematics -- comes from the robot description
``omnistair/assets/robots/g1_29dof.json`` (the robot half of an ``omnistair loco export`` of the stair
task, written by ``scripts/g1_description.py``). The YAML's one Python tag (``joint_ids:
!!python/object/apply:builtins.slice``) is read by a safe loader that knows this tag and no other.

Every problem is one line naming the file and the key or term (:class:`PolicyMetadataError`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from omnistair.deploy.metadata import GroupSpec, PolicyMetadataError, PolicySpec, TermSpec
from omnistair.grid import GRID

ONNX_FILE = Path("exported/policy.onnx")
YAML_FILE = Path("params/deploy.yaml")
ROBOT_DESCRIPTION = Path(__file__).resolve().parents[1] / "assets" / "robots" / "g1_29dof.json"
"""The G1 (29 DoF) as the stair task builds it: joints in SDK motor order, limits, physics, kinematics."""
ROBOT_KEYS: dict[str, str] = {
  "joint_names": "deploy.joint_names", "stiffness": "deploy.joint_stiffness", "damping": "deploy.joint_damping",
  "effort_limit": "deploy.joint_effort_limit", "armature": "deploy.joint_armature",
  "joint_pos_limits": "deploy.joint_pos_limits", "physics": "deploy.physics", "kinematics": "deploy.kinematics"}
"""Robot description key -> the policy metadata key of an ``omnistair loco export`` it is copied from."""
OBS_INPUT = "obs"
"""The ONNX input unitree_rl_lab's exporter names."""

ISAAC_TERMS: dict[str, tuple[str, dict]] = {
  "base_ang_vel": ("builtin_sensor", {"sensor_name": "robot/imu_ang_vel"}),
  "projected_gravity": ("projected_gravity", {}),
  "velocity_commands": ("generated_commands", {}),
  "joint_pos_rel": ("joint_pos_rel", {}),
  "joint_vel_rel": ("joint_vel_rel", {}),
  "last_action": ("last_action", {}),
}
"""Isaac Lab observation term -> (omnistair term function, its params): base_ang_vel is the pelvis angular
velocity in the pelvis frame (the IMU gyro), velocity_commands the (vx, vy, wz) command."""


class _DeployYamlLoader(yaml.SafeLoader):
  """PyYAML's safe loader plus the one Python tag unitree_rl_lab's deploy.yaml carries (a slice)."""


def _slice(loader: yaml.SafeLoader, node: yaml.Node) -> slice:
  return slice(*loader.construct_sequence(node))


_DeployYamlLoader.add_constructor("tag:yaml.org,2002:python/object/apply:builtins.slice", _slice)


def read_deploy_yaml(path: Path) -> dict:
  """The parsed deploy.yaml; a missing, unreadable or unsafe file is one line."""
  try:
    text = path.read_text()
  except FileNotFoundError as e:
    raise PolicyMetadataError(f"{path}: no such file (a unitree_rl_lab policy folder holds {YAML_FILE})") from e
  except (OSError, UnicodeDecodeError) as e:
    raise PolicyMetadataError(f"{path}: unreadable ({type(e).__name__}: {e})") from e
  try:
    doc = yaml.load(text, Loader=_DeployYamlLoader)  # noqa: S506 - a SafeLoader subclass with one slice tag
  except yaml.YAMLError as e:
    mark = getattr(e, "problem_mark", None)
    where = f" (line {mark.line + 1})" if mark is not None else ""
    problem = getattr(e, "problem", None) or str(e).splitlines()[0]
    raise PolicyMetadataError(f"{path}: not a deploy.yaml{where}: {problem}") from e
  if not isinstance(doc, dict):
    raise PolicyMetadataError(f"{path}: not a deploy.yaml (its top level is not a mapping)")
  return doc


def load_robot_description(path: Path = ROBOT_DESCRIPTION) -> dict:
  """The robot description JSON (see the module docstring)."""
  try:
    return json.loads(path.read_text())
  except (OSError, json.JSONDecodeError) as e:
    raise PolicyMetadataError(f"{path}: unreadable robot description ({type(e).__name__}: {e})") from e


class _Yaml:
  """Typed access to deploy.yaml's keys, each error one line naming the file and the key."""

  def __init__(self, doc: dict, source: Path):
    self.doc = doc
    self.source = source

  def error(self, key: str, what: str) -> PolicyMetadataError:
    return PolicyMetadataError(f"{self.source}: {key}: {what}")

  def get(self, key: str) -> Any:
    node: Any = self.doc
    for part in key.split("."):
      if not isinstance(node, dict) or part not in node:
        raise self.error(key, "missing")
      node = node[part]
    return node

  def floats(self, key: str, n: int, value: Any = None) -> np.ndarray:
    """A list of n finite numbers (a single number stands for n equal ones)."""
    v = self.get(key) if value is None else value
    if isinstance(v, (int, float)) and not isinstance(v, bool):
      v = [v] * n
    if not (isinstance(v, list) and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)):
      raise self.error(key, f"must be a list of numbers, got {_short(v)}")
    if len(v) != n:
      raise self.error(key, f"has {len(v)} values, want {n}")
    a = np.asarray(v, np.float64)
    if not np.isfinite(a).all():
      raise self.error(key, "holds a non-finite value")
    return a

  def clip(self, key: str, value: Any, n: int | None) -> np.ndarray | None:
    """null, one [lo, hi], or (n given) n of them; lo <= hi."""
    if value is None:
      return None
    pairs = [value] if (isinstance(value, list) and len(value) == 2 and all(
      isinstance(x, (int, float)) and not isinstance(x, bool) for x in value)) else value
    if not (isinstance(pairs, list) and all(isinstance(p, list) and len(p) == 2 for p in pairs)):
      raise self.error(key, f"must be null or [lo, hi] or a list of them, got {_short(value)}")
    try:
      a = np.asarray(pairs, np.float64)
    except (TypeError, ValueError) as e:
      raise self.error(key, f"must hold numbers ({e})") from e
    if n is not None and len(a) not in (1, n):
      raise self.error(key, f"has {len(a)} [lo, hi] pairs, want 1 or {n}")
    if not np.isfinite(a).all() or (a[:, 0] > a[:, 1]).any():
      raise self.error(key, "needs finite lo <= hi")
    return a


def _short(v: Any) -> str:
  s = repr(v)
  return s if len(s) <= 60 else s[:57] + "..."


def _joint_ids(y: _Yaml, num_motors: int) -> list[int]:
  ids = y.get("joint_ids_map")
  if not (isinstance(ids, list) and ids and all(isinstance(i, int) and not isinstance(i, bool) for i in ids)):
    raise y.error("joint_ids_map", f"must be a non-empty list of SDK motor indices, got {_short(ids)}")
  bad = [i for i in ids if not 0 <= i < num_motors]
  if bad:
    raise y.error("joint_ids_map", f"motor indices {bad} outside 0..{num_motors - 1} (the G1 has {num_motors})")
  if len(set(ids)) != len(ids):
    raise y.error("joint_ids_map", "names a motor twice")
  return ids


def _terms(y: _Yaml, num_joints: int, command_name: str, partial: bool = False) -> tuple[TermSpec, ...]:
  """The observation terms; ``partial``: the policy drives the first ``num_joints`` joints of the spec only, so
  its joint terms observe those (``params.joint_ids``)."""
  obs = y.get("observations")
  if not isinstance(obs, dict) or not obs:
    raise y.error("observations", "must be a non-empty mapping of Isaac Lab terms")
  terms = []
  for name, d in obs.items():
    key = f"observations.{name}"
    if name not in ISAAC_TERMS:
      raise y.error(key, f"unknown observation term (known: {', '.join(ISAAC_TERMS)})")
    if not isinstance(d, dict):
      raise y.error(key, "must be a mapping with scale, clip, history_length")
    func, params = ISAAC_TERMS[name]
    params = dict(params)
    if func == "generated_commands":
      params["command_name"] = (d.get("params") or {}).get("command_name", command_name)
    size = num_joints if func in ("joint_pos_rel", "joint_vel_rel", "last_action") else 3
    if partial and func in ("joint_pos_rel", "joint_vel_rel"):
      params["joint_ids"] = list(range(num_joints))
    for k in ("scale", "clip", "history_length"):
      if k not in d:
        raise y.error(f"{key}.{k}", "missing")
    scale = y.floats(f"{key}.scale", size, d["scale"]) if d["scale"] is not None else None
    clip = y.clip(f"{key}.clip", d["clip"], None)
    if clip is not None and len(clip) != 1:
      raise y.error(f"{key}.clip", "must be one [lo, hi] for the whole term")
    hist = d["history_length"]
    if not (isinstance(hist, int) and not isinstance(hist, bool) and hist >= 0):
      raise y.error(f"{key}.history_length", f"must be an integer >= 0, got {_short(hist)}")
    terms.append(TermSpec(name, func, params, (size,), None if clip is None else (float(clip[0, 0]), float(clip[0, 1])),
                          None if scale is None else tuple(float(s) for s in scale), hist, True))
  return tuple(terms)


def read_policy_folder(folder: str | Path, robot: dict | None = None) -> tuple[Path, PolicySpec]:
  """(the ONNX file, its :class:`PolicySpec`) of a unitree_rl_lab policy folder."""
  folder = Path(folder)
  onnx_path, yaml_path = folder / ONNX_FILE, folder / YAML_FILE
  if not onnx_path.is_file():
    raise PolicyMetadataError(f"{folder}: not a policy folder (no {ONNX_FILE}; unitree_rl_lab's layout is "
                              f"{ONNX_FILE} + {YAML_FILE})")
  y = _Yaml(read_deploy_yaml(yaml_path), yaml_path)
  robot = load_robot_description() if robot is None else robot
  motors = list(robot["joint_names"])
  ids = _joint_ids(y, len(motors))
  n = len(ids)
  held = [m for m in range(len(motors)) if m not in ids]  # motors the policy does not drive (motor order)
  joints = ids + held
  names = tuple(motors[i] for i in joints)
  kp, kd = _gains(y, robot, ids, joints)
  zeros = np.zeros(len(held))
  default = np.concatenate([y.floats("default_joint_pos", n), zeros])
  act = "actions.JointPositionAction"
  y.get(act)
  scale = np.concatenate([y.floats(f"{act}.scale", n), zeros])
  offset = np.concatenate([y.floats(f"{act}.offset", n), zeros])
  clip = y.clip(f"{act}.clip", y.get(f"{act}.clip"), n)
  if clip is not None:
    clip = np.concatenate([np.repeat(clip, n, axis=0) if len(clip) == 1 else clip,
                           np.asarray(robot["joint_pos_limits"], np.float64)[held]])
  step_dt = y.get("step_dt")
  if not (isinstance(step_dt, (int, float)) and not isinstance(step_dt, bool) and math.isfinite(step_dt)
          and step_dt > 0):
    raise y.error("step_dt", f"must be a positive number of seconds, got {_short(step_dt)}")
  physics = dict(robot["physics"])
  decimation = round(step_dt / physics["timestep"])
  if decimation < 1 or abs(decimation * physics["timestep"] - step_dt) > 1e-9:
    raise y.error("step_dt", f"{step_dt} s is not a whole number of physics steps of {physics['timestep']} s")
  physics["decimation"] = int(decimation)
  commands = y.get("commands")
  if not (isinstance(commands, dict) and len(commands) == 1):
    raise y.error("commands", f"must hold one velocity command, got {_short(commands)}")
  cmd_name = next(iter(commands))
  ranges = {}
  for k in ("lin_vel_x", "lin_vel_y", "ang_vel_z"):
    r = y.get(f"commands.{cmd_name}.ranges.{k}")
    ranges[k] = y.floats(f"commands.{cmd_name}.ranges.{k}", 2, r).tolist()
  terms = _terms(y, n, cmd_name, partial=bool(held))
  pick = lambda key: np.asarray(robot[key], np.float64)[joints]
  spec = PolicySpec(
    task=f"unitree_rl_lab:{folder.resolve().name}", joint_names=names, default_joint_pos=default,
    action_scale=scale, action_clip=None, stiffness=kp, damping=kd,
    effort_limit=pick("effort_limit"), armature=pick("armature"), joint_pos_limits=pick("joint_pos_limits"),
    groups={"policy": GroupSpec("policy", terms)}, inputs=((OBS_INPUT, ("policy",)),), map_grid=GRID,
    map_history=1, control_dt=float(step_dt), physics=physics, kinematics=dict(robot["kinematics"]),
    command={"name": cmd_name, "ranges": ranges}, action_offset=offset, target_clip=clip,
    action_joints=tuple(range(n)) if held else None)
  return onnx_path, spec


def _gains(y: _Yaml, robot: dict, ids: list[int], joints: list[int]) -> tuple[np.ndarray, np.ndarray]:
  """(stiffness, damping) in ``joints`` order (the policy's joints, then the held ones). deploy.yaml gives them
  per SDK motor (all motors: held joints keep the YAML's gain) or, for a policy of fewer joints, per policy joint
  (held joints then take the stair task's gain from the robot description)."""
  motors = len(robot["joint_names"])
  out = []
  for key in ("stiffness", "damping"):
    v = y.get(key)
    if isinstance(v, list) and len(v) == len(ids) and len(ids) < motors:
      task = np.asarray(robot[key], np.float64)
      per_motor = task.copy()
      per_motor[ids] = y.floats(key, len(ids))
    else:
      per_motor = y.floats(key, motors)
    out.append(per_motor[joints])
  return out[0], out[1]
