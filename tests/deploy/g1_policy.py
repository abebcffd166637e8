"""A synthetic G1 policy file for the deploy tests: hand-set metadata (the task's terms and layout, plausible
gains), the kinematics and collisions of mjlab's g1.xml, and a linear ONNX graph with known weights."""

import mujoco
import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from omnistair.deploy.metadata import POLICY_FORMAT, encode
from omnistair.sim.g1_physics import kinematic_chains
from omnistair.sim.scene import g1_xml_path

KNEES_BENT = {"hip_pitch": -0.312, "knee": 0.669, "ankle_pitch": -0.363, "elbow": 0.6}
"""mjlab's G1 knees-bent keyframe (both sides), plus shoulder pitch 0.2 and roll +-0.2."""


def g1_model() -> mujoco.MjModel:
  return mujoco.MjModel.from_xml_path(str(g1_xml_path()))


def g1_joint_names() -> list[str]:
  m = g1_model()
  return [m.joint(j).name for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]


def default_pose(names) -> list[float]:
  out = []
  for n in names:
    v = 0.0
    for k, x in KNEES_BENT.items():
      if f"_{k}_joint" in n:
        v = x
    if "shoulder_pitch" in n:
      v = 0.2
    if "shoulder_roll" in n:
      v = 0.2 if n.startswith("left") else -0.2
    out.append(v)
  return out


def _gains(n: str) -> tuple[float, float, float]:
  """(kp, kd, effort): legs and waist strong, arms weak."""
  if any(k in n for k in ("hip", "knee", "waist")):
    return 40.0, 2.5, 88.0
  if "ankle" in n:
    return 28.0, 1.8, 50.0
  return 14.0, 0.9, 25.0


def actor_terms(j: int) -> list[dict]:
  def term(name, func, params, shape, **kw):
    return {"name": name, "func": func, "params": params, "shape": shape, "clip": kw.get("clip"),
            "scale": kw.get("scale"), "history_length": kw.get("history", 0), "flatten_history_dim": True}

  return [term("base_ang_vel", "builtin_sensor", {"sensor_name": "robot/imu_ang_vel"}, [3]),
          term("projected_gravity", "projected_gravity", {}, [3]),
          term("command", "generated_commands", {"command_name": "twist"}, [3]),
          term("joint_pos", "joint_pos_rel", {"biased": True}, [j]),
          term("joint_vel", "joint_vel_rel", {}, [j]),
          term("actions", "last_action", {}, [j])]


def map_terms() -> list[dict]:
  return [{"name": "height_map", "func": "height_map", "params": {"clip": [-1.0, 1.0]}, "shape": [28, 20],
           "clip": None, "scale": None, "history_length": 5, "flatten_history_dim": False}]


def robot_collisions(model) -> dict:
  """mjlab's FULL_COLLISION on g1.xml: every *_collision geom collides; feet condim 3, priority 1, friction 0.6."""
  out = {}
  for g in range(model.ngeom):
    n = model.geom(g).name
    if n.endswith("_collision"):
      foot = "_foot" in n
      out[n] = {"contype": 1, "conaffinity": 1, "condim": 3 if foot else 1, "priority": 1 if foot else 0,
                "friction": [0.6, 0.005, 0.0001] if foot else model.geom_friction[g].tolist()}
  return out


def g1_values() -> dict:
  m = g1_model()
  names = g1_joint_names()
  kp, kd, eff = zip(*(_gains(n) for n in names))
  ranges = [m.joint(n).range.tolist() for n in names]
  return {
    "deploy.format": POLICY_FORMAT, "deploy.task": "synthetic", "deploy.joint_names": names,
    "deploy.default_joint_pos": default_pose(names),
    "deploy.action_scale": [0.25 * e / k for e, k in zip(eff, kp)], "deploy.action_clip": None,
    "deploy.joint_stiffness": list(kp), "deploy.joint_damping": list(kd), "deploy.joint_effort_limit": list(eff),
    "deploy.joint_armature": [0.02] * len(names), "deploy.joint_pos_limits": ranges,
    "deploy.observations": {"actor": actor_terms(len(names)), "actor_map": map_terms()},
    "deploy.policy_inputs": [{"name": "obs", "groups": ["actor"]}, {"name": "actor_map", "groups": ["actor_map"]}],
    "deploy.map_grid": {"nx": 28, "ny": 20, "resolution": 0.05, "x_min": -0.7, "y_min": -0.5},
    "deploy.map_history": 5, "deploy.control_dt": 0.02,
    "deploy.physics": {"timestep": 0.005, "decimation": 4,
                       "option": {"timestep": 0.005, "integrator": "implicitfast", "cone": "pyramidal",
                                  "iterations": 10, "ls_iterations": 20, "ccd_iterations": 500},
                       "robot_geoms": robot_collisions(m)},
    "deploy.kinematics": kinematic_chains(m, "pelvis", ("left_foot", "right_foot")),
    "deploy.command": {"name": "twist", "ranges": {"lin_vel_x": [-1.0, 1.0], "lin_vel_y": [-0.6, 0.6],
                                                   "ang_vel_z": [-1.0, 1.0]}},
  }


def write_policy(path, values: dict | None = None, weight: np.ndarray | None = None, map_gain: float = 0.0,
                 drop: tuple[str, ...] = (), raw: dict | None = None, obs_dim: int | None = None) -> str:
  """A linear policy: actions = obs @ weight + map_gain * mean(actor_map), with ``values`` as metadata
  (minus the keys in ``drop``; ``raw`` entries written as given)."""
  values = dict(g1_values() if values is None else values)
  j = len(values["deploy.joint_names"])
  d = obs_dim if obs_dim is not None else 9 + 3 * j
  w = np.zeros((d, j), np.float32) if weight is None else weight.astype(np.float32)
  nodes = [helper.make_node("MatMul", ["obs", "W"], ["lin"]),
           helper.make_node("ReduceMean", ["actor_map"], ["m"], keepdims=0),
           helper.make_node("Mul", ["m", "g"], ["mg"]),
           helper.make_node("Add", ["lin", "mg"], ["actions"])]
  graph = helper.make_graph(
    nodes, "policy",
    [helper.make_tensor_value_info("obs", TensorProto.FLOAT, [1, d]),
     helper.make_tensor_value_info("actor_map", TensorProto.FLOAT, [1, 5, 28, 20])],
    [helper.make_tensor_value_info("actions", TensorProto.FLOAT, [1, j])],
    [numpy_helper.from_array(w, "W"), numpy_helper.from_array(np.float32(map_gain).reshape(()), "g")])
  model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])
  model.ir_version = 9
  meta = encode({k: v for k, v in values.items() if k not in drop})
  meta.update(raw or {})
  for k, v in meta.items():
    e = model.metadata_props.add()
    e.key, e.value = k, v
  onnx.save(model, str(path))
  return str(path)


