"""The G1 as the policy trained with it, in plain MuJoCo (C, CPU): MJCF, actuators, armature, contacts.

:func:`build_physics_model` takes the scene of :func:`omnistair.sim.scene.build_spec` (mjlab's ``g1.xml``,
ground, terrain, the ``mid360`` site) and applies what mjlab's task applied to it, read from the policy
metadata (``deploy.*``): one ``<position>`` actuator per joint with the policy's gains and torque limit
(mjlab's ``BuiltinPositionActuator``: ``ctrllimited`` off, ``forcerange`` = effort limit), the joint
armature, the robot's collision properties (geoms not listed collide with nothing, as mjlab's
``CollisionCfg`` leaves them) and the solver options. :class:`PhysicsG1` steps it with the PD law
recomputed by MuJoCo at every physics step from the latest joint command, and reads the robot state
the onboard controller gets (joint encoders, IMU orientation and gyro).

:func:`kinematic_chains` and :func:`robot_geoms` read a compiled model for the exporter
(:mod:`omnistair.tasks.policy_metadata`).
"""

from __future__ import annotations

import mujoco
import numpy as np

from omnistair.deploy.messages import JointCommand, RobotState
from omnistair.deploy.metadata import PolicySpec
from omnistair.perception.frames import yaw_to_quat
from omnistair.sim.scene import build_spec
from omnistair.terrain.heights import height_at
from omnistair.terrain.spec import TerrainSpec

SOLE_SITES = ("left_foot", "right_foot")
"""The sites whose lowest one is the foot frame's support height (omnistair.tasks.mdp.FEET_SITES)."""
GYRO_SENSOR = "imu_ang_vel"
"""The pelvis gyro of ``g1.xml`` (mjlab: ``robot/imu_ang_vel``)."""

_INTEGRATORS = {"euler": mujoco.mjtIntegrator.mjINT_EULER, "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
                "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT, "rk4": mujoco.mjtIntegrator.mjINT_RK4}
_CONES = {"pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL, "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC}
_SOLVERS = {"newton": mujoco.mjtSolver.mjSOL_NEWTON, "cg": mujoco.mjtSolver.mjSOL_CG, "pgs": mujoco.mjtSolver.mjSOL_PGS}
_JACOBIANS = {"auto": mujoco.mjtJacobian.mjJAC_AUTO, "dense": mujoco.mjtJacobian.mjJAC_DENSE,
              "sparse": mujoco.mjtJacobian.mjJAC_SPARSE}


def kinematic_chains(model: mujoco.MjModel, root: str = "pelvis", sites: tuple[str, ...] = SOLE_SITES,
                     prefix: str = "") -> dict:
  """Body chains from ``root`` to each site (``deploy.kinematics``); ``prefix``: the entity's name prefix
  in the model (mjlab's scene: ``"robot/"``), dropped from the names."""

  def name(obj, i: int) -> str:
    n = mujoco.mj_id2name(model, obj, i) or ""
    return n[len(prefix):] if prefix and n.startswith(prefix) else n

  root_id = model.body(prefix + root).id
  out = {}
  for site in sites:
    sid = model.site(prefix + site).id
    chain, b = [], int(model.site_bodyid[sid])
    while b != root_id:
      if b == 0:
        raise ValueError(f"site {site!r} is not below body {root!r}")
      joints = [j for j in range(model.njnt) if model.jnt_bodyid[j] == b]
      if len(joints) > 1 or any(model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE for j in joints):
        raise ValueError(f"body {name(mujoco.mjtObj.mjOBJ_BODY, b)!r}: only one hinge joint per body is supported")
      link = {"body": name(mujoco.mjtObj.mjOBJ_BODY, b), "pos": model.body_pos[b].tolist(),
              "quat": model.body_quat[b].tolist(), "joint": None}
      if joints:
        j = joints[0]
        link.update(joint=name(mujoco.mjtObj.mjOBJ_JOINT, j), joint_pos=model.jnt_pos[j].tolist(),
                    axis=model.jnt_axis[j].tolist())
      chain.append(link)
      b = int(model.body_parentid[b])
    out[site] = {"links": chain[::-1], "site_pos": model.site_pos[sid].tolist(),
                 "site_quat": model.site_quat[sid].tolist()}
  return {"root": root, "sites": out}


def robot_geoms(model: mujoco.MjModel, prefix: str = "robot/") -> dict:
  """Collision properties of the robot's colliding geoms, by name without ``prefix``."""
  out = {}
  for g in range(model.ngeom):
    n = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
    if not n.startswith(prefix) or (model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0):
      continue
    out[n[len(prefix):]] = {"contype": int(model.geom_contype[g]), "conaffinity": int(model.geom_conaffinity[g]),
                            "condim": int(model.geom_condim[g]), "priority": int(model.geom_priority[g]),
                            "friction": model.geom_friction[g].tolist()}
  return out


def _apply_options(model: mujoco.MjModel, physics: dict) -> None:
  opt = dict(physics.get("option") or {})
  model.opt.timestep = float(physics["timestep"])
  if "integrator" in opt:
    model.opt.integrator = _INTEGRATORS[opt["integrator"]]
  if "cone" in opt:
    model.opt.cone = _CONES[opt["cone"]]
  if "solver" in opt:
    model.opt.solver = _SOLVERS[opt["solver"]]
  if "jacobian" in opt:
    model.opt.jacobian = _JACOBIANS[opt["jacobian"]]
  for k in ("impratio", "tolerance", "ls_tolerance"):
    if k in opt:
      setattr(model.opt, k, float(opt[k]))
  for k in ("iterations", "ls_iterations", "ccd_iterations"):
    if k in opt:
      setattr(model.opt, k, int(opt[k]))
  if "gravity" in opt:
    model.opt.gravity[:] = opt["gravity"]
  for flag in opt.get("disableflags") or ():
    model.opt.disableflags |= int(getattr(mujoco.mjtDisableBit, f"mjDSBL_{flag.upper()}"))
  for flag in opt.get("enableflags") or ():
    model.opt.enableflags |= int(getattr(mujoco.mjtEnableBit, f"mjENBL_{flag.upper()}"))


def build_physics_spec(policy: PolicySpec, terrain: TerrainSpec) -> mujoco.MjSpec:
  """The editable scene with the policy's actuators and armature applied."""
  spec = build_spec(terrain)
  for name, kp, kd, effort, arm in zip(policy.joint_names, policy.stiffness, policy.damping, policy.effort_limit,
                                       policy.armature):
    joint = spec.joint(name)
    if joint is None:
      raise ValueError(f"the policy's joint {name!r} is not in the G1 model")
    joint.armature = float(arm)
    a = spec.add_actuator(name=name, target=name)
    a.trntype = mujoco.mjtTrn.mjTRN_JOINT
    a.dyntype = mujoco.mjtDyn.mjDYN_NONE
    a.gaintype = mujoco.mjtGain.mjGAIN_FIXED
    a.biastype = mujoco.mjtBias.mjBIAS_AFFINE
    a.gainprm[0] = float(kp)
    a.biasprm[1] = -float(kp)
    a.biasprm[2] = -float(kd)
    a.inheritrange = 0.0
    a.ctrllimited = False
    a.forcelimited = True
    a.forcerange[:] = [-float(effort), float(effort)]
  return spec


def _apply_robot_geoms(model: mujoco.MjModel, geoms: dict) -> None:
  """The robot's collision properties by geom name; robot geoms not listed collide with nothing (terrain
  geoms, on the world body, are left as built)."""
  for g in range(model.ngeom):
    if model.geom_bodyid[g] == 0:
      continue
    p = geoms.get(model.geom(g).name)
    if p is None:
      model.geom_contype[g] = model.geom_conaffinity[g] = 0
      continue
    model.geom_contype[g], model.geom_conaffinity[g] = p["contype"], p["conaffinity"]
    model.geom_condim[g], model.geom_priority[g] = p["condim"], p["priority"]
    model.geom_friction[g] = p["friction"]


def build_physics_model(policy: PolicySpec, terrain: TerrainSpec) -> mujoco.MjModel:
  """Compiled model of the policy's G1 on ``terrain`` with the training physics options."""
  model = build_physics_spec(policy, terrain).compile()
  _apply_robot_geoms(model, dict(policy.physics.get("robot_geoms") or {}))
  _apply_options(model, policy.physics)
  return model


class PhysicsG1:
  """The simulated robot: takes joint commands, steps the physics, gives the robot state."""

  def __init__(self, model: mujoco.MjModel):
    self.model = model
    self.data = mujoco.MjData(model)
    hinges = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    self.joint_names = tuple(model.joint(j).name for j in hinges)
    """The robot's joint order (the MJCF's)."""
    self._qadr = np.array([model.jnt_qposadr[j] for j in hinges])
    self._dadr = np.array([model.jnt_dofadr[j] for j in hinges])
    self._act = np.array([model.actuator(n).id for n in self.joint_names])
    free = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE][0]
    self._free_q, self._free_d = int(model.jnt_qposadr[free]), int(model.jnt_dofadr[free])
    sid = model.sensor(GYRO_SENSOR).id
    self._gyro = slice(int(model.sensor_adr[sid]), int(model.sensor_adr[sid]) + 3)
    self._soles = np.array([model.site(s).id for s in SOLE_SITES])
    self._base_body = int(model.jnt_bodyid[free])
    self.t = 0.0

  def reset(self, base_pos: np.ndarray, base_quat: np.ndarray, joint_pos: np.ndarray | None = None) -> None:
    """Place the robot (pelvis pose, joints in the robot's order; None: zeros) at rest, t = 0."""
    mujoco.mj_resetData(self.model, self.data)
    d = self.data
    d.qpos[self._free_q:self._free_q + 3] = base_pos
    d.qpos[self._free_q + 3:self._free_q + 7] = np.asarray(base_quat) / np.linalg.norm(base_quat)
    if joint_pos is not None:
      d.qpos[self._qadr] = joint_pos
      d.ctrl[self._act] = joint_pos
    self.t = 0.0
    mujoco.mj_forward(self.model, d)

  def place(self, terrain: TerrainSpec, xy: tuple[float, float], yaw: float, joint_pos: np.ndarray,
            clearance: float = 0.005) -> None:
    """:meth:`reset` at a start pose on ``terrain``: heading ``yaw``, joints ``joint_pos`` (robot order), the
    lowest sole ``clearance`` above the highest terrain under the soles, at rest."""
    quat = yaw_to_quat(yaw)
    self.reset(np.array([xy[0], xy[1], 1.0]), quat, joint_pos)
    soles = self.sole_positions()
    ground = float(height_at(terrain, soles[:, 0], soles[:, 1]).max())
    z = 1.0 + ground + clearance - float(soles[:, 2].min())
    self.reset(np.array([xy[0], xy[1], z]), quat, joint_pos)

  def apply(self, cmd: JointCommand) -> None:
    """Set the PD law MuJoCo computes at every physics step: gains and target of each joint (robot order)."""
    m, a = self.model, self._act
    m.actuator_gainprm[a, 0] = cmd.kp
    m.actuator_biasprm[a, 1] = -np.asarray(cmd.kp)
    m.actuator_biasprm[a, 2] = -np.asarray(cmd.kd)
    self.data.ctrl[a] = cmd.q
    self.data.qfrc_applied[self._dadr] = cmd.tau_ff + np.asarray(cmd.kd) * np.asarray(cmd.dq)

  def step(self, n: int = 1, forward: bool = True) -> None:
    """n physics steps, then the derived quantities (sensors, site poses) of the new state; ``forward`` False:
    those of the last step left as it computed them (of the state it started from, as a robot's 500 Hz
    loop reads its sensors)."""
    for _ in range(n):
      mujoco.mj_step(self.model, self.data)
    if forward:
      mujoco.mj_forward(self.model, self.data)
    self.t += n * self.model.opt.timestep

  def state(self) -> RobotState:
    """What the robot's low-level interface reports now."""
    d = self.data
    return RobotState(self.t, d.qpos[self._qadr].copy(), d.qvel[self._dadr].copy(),
                      d.qpos[self._free_q + 3:self._free_q + 7].copy(), d.sensordata[self._gyro].copy())

  def base_pose(self) -> tuple[np.ndarray, np.ndarray]:
    d = self.data
    return d.qpos[self._free_q:self._free_q + 3].copy(), d.qpos[self._free_q + 3:self._free_q + 7].copy()

  def base_velocity(self) -> tuple[np.ndarray, np.ndarray]:
    """(linear velocity [3] in the world frame, angular velocity [3] in the pelvis frame) of the free joint."""
    d = self.data
    return d.qvel[self._free_d:self._free_d + 3].copy(), d.qvel[self._free_d + 3:self._free_d + 6].copy()

  def base_rotation(self) -> np.ndarray:
    """The pelvis' rotation matrix [3, 3] as MuJoCo last computed it (``xmat``: after a step without
    ``forward``, that of the state the step started from)."""
    return self.data.xmat[self._base_body].reshape(3, 3).copy()

  def set_base_wrench(self, force: np.ndarray, torque: np.ndarray) -> None:
    """An external force and torque (world frame) on the pelvis from now on (zeros: none)."""
    self.data.xfrc_applied[self._base_body, :3] = force
    self.data.xfrc_applied[self._base_body, 3:] = torque

  def joint_torques(self) -> np.ndarray:
    """The actuators' torques [J] (robot order) as MuJoCo computed them in the last step."""
    return self.data.actuator_force[self._act].copy()

  def base_lin_vel_b(self) -> np.ndarray:
    """Pelvis linear velocity in the pelvis frame (MuJoCo's free joint velocity is in the world frame)."""
    from omnistair.perception.frames import quat_to_mat

    _, q = self.base_pose()
    return quat_to_mat(q).T @ self.data.qvel[self._free_d:self._free_d + 3]

  def sole_positions(self) -> np.ndarray:
    return self.data.site_xpos[self._soles].copy()
