"""The policy runner: a policy ONNX file configured entirely from its metadata (or a unitree_rl_lab policy
folder, :mod:`omnistair.deploy.unitree_rl_lab`), run with onnxruntime.

The file is opened once (:class:`PolicyModel`: session, metadata, their checks, the warm-up); a
:class:`PolicyRunner` runs it in one robot joint order, with its own observation history.

Per policy step: observations (:class:`~omnistair.deploy.observations.ObservationAssembler`) fed to the
ONNX inputs named in ``deploy.policy_inputs`` (batch 1), the action clipped to ``deploy.action_clip``
(when set), joint targets ``default + scale * action`` (Sec. III-A: theta_des = theta_def + a_t),
handed out in the robot's joint order with the policy's PD gains. Joints are matched by name
(:class:`JointMap`), never by position.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from omnistair.deploy.metadata import PolicyMetadataError, parse
from omnistair.deploy.observations import ObservationAssembler, ObservationInputs, check_terms
from omnistair.deploy.unitree_rl_lab import read_policy_folder
from omnistair.errors import InputFileError
from omnistair.perception.onnx_session import onnx_session


class PolicyModelError(InputFileError):
  """The policy file is missing, unreadable, or its inputs and outputs differ from its metadata."""


class JointMap:
  """Index maps between the robot's joint order and the policy's, by name."""

  def __init__(self, policy_names: tuple[str, ...], robot_names: tuple[str, ...] | None, source: str = "policy"):
    robot_names = tuple(policy_names if robot_names is None else robot_names)
    missing = [n for n in policy_names if n not in robot_names]
    extra = [n for n in robot_names if n not in policy_names]
    if missing or extra or len(set(robot_names)) != len(robot_names):
      raise PolicyMetadataError(f"{source}: the robot's joints differ from the policy's deploy.joint_names "
                                f"(missing on the robot: {missing}, unknown to the policy: {extra})")
    self.robot_names = robot_names
    self.policy_names = tuple(policy_names)
    pos = {n: i for i, n in enumerate(robot_names)}
    self.policy_from_robot = np.array([pos[n] for n in policy_names])
    """robot_array[policy_from_robot] is in the policy's order."""
    self.robot_from_policy = np.argsort(self.policy_from_robot)
    """policy_array[robot_from_policy] is in the robot's order."""

  def to_policy(self, robot_array: np.ndarray) -> np.ndarray:
    return np.asarray(robot_array)[self.policy_from_robot]

  def to_robot(self, policy_array: np.ndarray) -> np.ndarray:
    return np.asarray(policy_array)[self.robot_from_policy]


@dataclass(frozen=True)
class PolicyOutput:
  """One policy step."""

  action: np.ndarray  # [A] raw action after the clip (action order: spec.action_joints or all), float32
  targets: np.ndarray  # [J] joint position targets (robot order)
  observations: dict[str, np.ndarray]  # group -> float32 array (no batch axis)


class PolicyModel:
  """A policy ONNX file opened once: its onnxruntime session and its metadata (:attr:`spec`), checked
  against each other and warmed up. Runners (:class:`PolicyRunner`) of any robot joint order share it."""

  def __init__(self, path: str | Path, num_threads: int = 1, providers: list[str] | None = None):
    self.path = Path(path)
    """What was given: the ONNX file, or the unitree_rl_lab policy folder."""
    if not self.path.exists():
      raise PolicyModelError(f"{self.path}: no such policy file or folder")
    folder_spec = None
    self.onnx_path = self.path
    """The ONNX file."""
    if self.path.is_dir():
      self.onnx_path, folder_spec = read_policy_folder(self.path)
    self.session = onnx_session(self.onnx_path, num_threads, providers or ["CPUExecutionProvider"], PolicyModelError)
    src = str(self.path)
    self.spec = folder_spec or parse(dict(self.session.get_modelmeta().custom_metadata_map), src)
    check_terms(self.spec, src)
    self.output = self._check_io(src)
    """The name of the ONNX output (the actions)."""
    self.warmup()

  def _check_io(self, src: str) -> str:
    ins = {i.name: i for i in self.session.get_inputs()}
    want = [name for name, _ in self.spec.inputs]
    if sorted(ins) != sorted(want):
      raise PolicyModelError(f"{src}: ONNX inputs {sorted(ins)} differ from deploy.policy_inputs {want}")
    for name, groups in self.spec.inputs:
      shapes = [self.spec.groups[g].out_shape for g in groups]
      if len({s[:-1] for s in shapes}) != 1:
        raise PolicyModelError(f"{src}: input {name!r}: groups {list(groups)} of shapes {shapes} do not concatenate")
      shape = (1, *shapes[0][:-1], sum(s[-1] for s in shapes))
      got = tuple(ins[name].shape)
      if len(got) != len(shape) or any(isinstance(g, int) and g != s for g, s in zip(got, shape)):
        raise PolicyModelError(f"{src}: ONNX input {name!r} has shape {list(got)}, the observation groups "
                               f"{list(groups)} give {list(shape)}")
    outs = self.session.get_outputs()
    if len(outs) != 1 or (isinstance(outs[0].shape[-1], int) and outs[0].shape[-1] != self.spec.num_actions):
      raise PolicyModelError(f"{src}: want one output of {self.spec.num_actions} actions, got "
                             f"{[(o.name, o.shape) for o in outs]}")
    return outs[0].name

  def warmup(self) -> None:
    """One inference on zeros (onnxruntime's first run allocates and is slow)."""
    feeds = {name: np.zeros((1, *self.spec.groups[gs[0]].out_shape[:-1],
                             sum(self.spec.groups[g].out_shape[-1] for g in gs)), np.float32)
             for name, gs in self.spec.inputs}
    self.session.run([self.output], feeds)

  def run(self, feeds: dict[str, np.ndarray]) -> np.ndarray:
    """The raw action [J] (policy order, float32) of ONNX feeds."""
    return np.asarray(self.session.run([self.output], feeds)[0], np.float32).reshape(-1)


def open_policy(policy: str | Path | PolicyModel, num_threads: int = 1,
                providers: list[str] | None = None) -> PolicyModel:
  """The :class:`PolicyModel` of a policy file, or the one given (opened before: its threads and providers stand)."""
  return policy if isinstance(policy, PolicyModel) else PolicyModel(policy, num_threads, providers)


class PolicyRunner:
  """Runs a policy on robot readings; everything about the policy comes from its metadata. ``policy``: the
  file, or its :class:`PolicyModel` (see :func:`open_policy`)."""

  def __init__(self, policy: str | Path | PolicyModel, robot_joint_names: tuple[str, ...] | None = None,
               num_threads: int = 1, providers: list[str] | None = None):
    self.model = open_policy(policy, num_threads, providers)
    self.path = self.model.path
    self.session = self.model.session
    self.spec = self.model.spec
    self.joints = JointMap(self.spec.joint_names, robot_joint_names, str(self.path))
    self.assembler = ObservationAssembler(self.spec, tuple(dict.fromkeys(g for _, gs in self.spec.inputs for g in gs)))
    self.last_action = np.zeros(self.spec.num_actions, np.float32)

  @property
  def default_pose(self) -> np.ndarray:
    """Default joint positions in the robot's order."""
    return self.joints.to_robot(self.spec.default_joint_pos)

  @property
  def stiffness(self) -> np.ndarray:
    return self.joints.to_robot(self.spec.stiffness)

  @property
  def damping(self) -> np.ndarray:
    return self.joints.to_robot(self.spec.damping)

  def reset(self) -> None:
    """Before the first step of an episode: zero last action, histories refilled by the next frame."""
    self.assembler.reset()
    self.last_action = np.zeros(self.spec.num_actions, np.float32)

  def inputs(self, joint_pos: np.ndarray, joint_vel: np.ndarray, base_quat: np.ndarray, gyro: np.ndarray,
             command: np.ndarray, height_map: np.ndarray | None) -> ObservationInputs:
    """Observation inputs from robot readings (joint arrays in the robot's order)."""
    return ObservationInputs(self.joints.to_policy(joint_pos), self.joints.to_policy(joint_vel),
                             np.asarray(base_quat, np.float64), np.asarray(gyro, np.float64),
                             np.asarray(command, np.float64), self.last_action, height_map)

  def clip(self, action: np.ndarray) -> np.ndarray:
    """A raw action (policy order) clipped to ``deploy.action_clip`` when the policy sets one, float32."""
    a = np.asarray(action, np.float32)
    c = self.spec.action_clip
    return a if c is None else np.clip(a, -c, c)

  def _targets_of_clipped(self, a: np.ndarray) -> np.ndarray:
    s = self.spec
    offset = s.default_joint_pos if s.action_offset is None else s.action_offset
    q = offset + s.action_scale * s.expand_action(a.astype(np.float64))
    if s.target_clip is not None:
      q = np.clip(q, s.target_clip[:, 0], s.target_clip[:, 1])
    return self.joints.to_robot(q)

  def targets(self, action: np.ndarray) -> np.ndarray:
    """Joint targets (robot order) of a raw action (policy order): offset + scale * clip(action), the offset
    the default pose unless the policy has its own, then the policy's target clip if it has one."""
    return self._targets_of_clipped(self.clip(action))

  def feeds(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """ONNX feeds (batch 1) of the observation groups."""
    return {name: np.concatenate([obs[g] for g in groups], axis=-1)[None].astype(np.float32, copy=False)
            for name, groups in self.spec.inputs}

  def step(self, x: ObservationInputs) -> PolicyOutput:
    """One policy step: observations, inference, targets; the action becomes the next last action."""
    obs = self.assembler.compute(x)
    a = self.clip(self.model.run(self.feeds(obs)))
    self.last_action = a
    return PolicyOutput(a, self._targets_of_clipped(a), obs)
