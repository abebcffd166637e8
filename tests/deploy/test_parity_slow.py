"""Parity with training: the deploy runtime, fed the states of the mjlab task through its own MuJoCo model,
computes the task's actor observation (noise off) and, from the same action, the same joint targets.

The sim-to-sim bug classes this guards: joint order, default pose, action scale, gains, observation
scaling and clipping, history order, quaternion order, IMU frame, map frame and support height.
"""

import mujoco
import numpy as np
import pytest
import torch

from omnistair.deploy.kinematics import SiteKinematics
from omnistair.deploy.policy import PolicyRunner
from omnistair.grid import GRID
from omnistair.perception.frames import FootFrame
from omnistair.sim.g1_physics import PhysicsG1, build_physics_model
from omnistair.terrain.spec import TerrainSpec

pytestmark = pytest.mark.slow
TASK = "Omnistair-Stairs-Unitree-G1"
STEPS = 40
TOL = 1e-5


@pytest.fixture(scope="module")
def env():
  from mjlab.tasks.registry import load_env_cfg

  from omnistair.tasks.tools import make_env

  cfg = load_env_cfg(TASK, play=True)  # play: observation noise off
  cfg.events.pop("encoder_bias")  # the encoders of the deploy model are exact
  e = make_env(TASK, 1, "cpu", play=True, seed=7, env_cfg=cfg)
  yield e
  e.close()


def _near_raster_edge(xy: np.ndarray, hf, eps: float = 1e-4) -> np.ndarray:
  """Points within eps of a cell boundary of the env's nearest-cell raster (float32 rounding may pick
  either neighbour there)."""
  u = (xy[..., 0] - float(hf.x0)) / hf.resolution
  v = (xy[..., 1] - float(hf.y0)) / hf.resolution
  d = np.minimum(np.abs(u - np.round(u)), np.abs(v - np.round(v))) * hf.resolution
  return d < eps


def test_runtime_observation_and_targets_equal_the_tasks(env, exported_policy):
  from omnistair.tasks.mdp import get_height_field

  _, path = exported_policy
  spec = PolicyRunner(path).spec
  robot_sim = PhysicsG1(build_physics_model(spec, TerrainSpec((), name="flat")))
  runner = PolicyRunner(path, robot_joint_names=robot_sim.joint_names)
  kin = SiteKinematics(spec.kinematics, spec.joint_names)
  robot = env.scene["robot"]
  hf = get_height_field(env)
  qa, va = robot.indexing.free_joint_q_adr.numpy(), robot.indexing.free_joint_v_adr.numpy()
  jqa, jva = robot.indexing.joint_q_adr.numpy(), robot.indexing.joint_v_adr.numpy()
  assert tuple(robot.joint_names) == robot_sim.joint_names == spec.joint_names
  rng = torch.Generator().manual_seed(0)
  obs, _ = env.reset()
  runner.reset()
  act = torch.zeros(1, 29)
  compared = edge_cells = resets = targets_checked = 0
  for k in range(STEPS + 1):
    # copy the env's state into the deploy model and read the robot's sensors there
    qpos = env.sim.data.qpos[0].numpy().astype(np.float64)
    qvel = env.sim.data.qvel[0].numpy().astype(np.float64)
    d = robot_sim.data
    d.qpos[robot_sim._free_q:robot_sim._free_q + 7] = qpos[qa]
    d.qvel[robot_sim._free_d:robot_sim._free_d + 6] = qvel[va]
    d.qpos[robot_sim._qadr] = qpos[jqa]
    d.qvel[robot_sim._dadr] = qvel[jva]
    mujoco.mj_forward(robot_sim.model, d)
    s = robot_sim.state()
    pos, quat = robot_sim.base_pose()
    # the runtime's foot frame (support z from its own kinematics) and the terrain map in it
    frame = FootFrame.from_base(pos, quat, kin.lowest_site_z(pos, quat, runner.joints.to_policy(s.joint_pos)))
    world = frame.to_world_xy(GRID.centers_xy())
    hmap = hf.sample(torch.as_tensor(world, dtype=torch.float32)).numpy().astype(np.float64) - frame.z
    cmd = env.command_manager.get_command("twist")[0].numpy()
    x = runner.inputs(s.joint_pos, s.joint_vel, s.base_quat, s.gyro, cmd, hmap)
    x.last_action = act[0].numpy()
    groups = runner.assembler.compute(x)
    np.testing.assert_allclose(groups["actor"], obs["actor"][0].numpy(), rtol=TOL, atol=TOL, err_msg=f"step {k}")
    m_env, m_rt = obs["actor_map"][0].numpy(), groups["actor_map"]
    bad = np.abs(m_env - m_rt) > TOL
    edge = _near_raster_edge(world, hf)
    assert not (bad[-1] & ~edge).any(), f"step {k}: map cells differ away from raster edges"
    compared += bad[-1].size
    edge_cells += int(bad[-1].sum())
    if k == STEPS:
      break
    # the same action -> the same joint targets
    act = torch.randn(1, 29, generator=rng) * 0.5
    obs, _, term, trunc, _ = env.step(act)
    if bool(term[0] or trunc[0]):  # the env reset itself (targets zeroed): so does the runtime
      runner.reset()
      act = torch.zeros(1, 29)
      resets += 1
      continue
    np.testing.assert_allclose(runner.targets(act[0].numpy()), robot.data.joint_pos_target[0].numpy(),
                               rtol=TOL, atol=TOL, err_msg=f"step {k}")
    targets_checked += 1
  assert edge_cells <= 0.001 * compared and targets_checked >= STEPS - 2 * resets - 1


def test_deploy_physics_is_the_tasks(env, exported_policy):
  """Same MJCF, actuators, armature, contacts and solver options as the mjlab task's compiled model."""
  _, path = exported_policy
  spec = PolicyRunner(path).spec
  m1 = build_physics_model(spec, TerrainSpec((), name="flat"))
  m0 = env.sim.mj_model
  for n in spec.joint_names:
    j0, j1 = m0.joint("robot/" + n), m1.joint(n)
    a0, a1 = m0.actuator("robot/" + n), m1.actuator(n)
    assert m0.dof_armature[j0.dofadr[0]] == m1.dof_armature[j1.dofadr[0]]
    assert m0.dof_damping[j0.dofadr[0]] == m1.dof_damping[j1.dofadr[0]]
    assert m0.dof_frictionloss[j0.dofadr[0]] == m1.dof_frictionloss[j1.dofadr[0]]
    np.testing.assert_array_equal(j0.range, j1.range)
    np.testing.assert_array_equal(a0.gainprm[:3], a1.gainprm[:3])
    np.testing.assert_array_equal(a0.biasprm[:3], a1.biasprm[:3])
    np.testing.assert_array_equal(a0.forcerange, a1.forcerange)
    assert m0.actuator_ctrllimited[a0.id] == m1.actuator_ctrllimited[a1.id] == 0
  for f in ("timestep", "integrator", "cone", "solver", "jacobian", "iterations", "ls_iterations",
            "ccd_iterations", "impratio", "tolerance", "ls_tolerance", "disableflags", "enableflags"):
    assert getattr(m0.opt, f) == getattr(m1.opt, f), f
  robot0 = {m0.geom(g).name[len("robot/"):]: g for g in range(m0.ngeom) if m0.geom(g).name.startswith("robot/")}
  for g in range(m1.ngeom):
    if m1.geom_bodyid[g] == 0:
      continue
    name = m1.geom(g).name
    if name in robot0:
      g0 = robot0[name]
      for f in ("geom_contype", "geom_conaffinity", "geom_condim", "geom_priority", "geom_friction", "geom_solref",
                "geom_solimp", "geom_margin", "geom_size"):
        np.testing.assert_array_equal(getattr(m0, f)[g0], getattr(m1, f)[g], err_msg=f"{name} {f}")
    else:
      assert m1.geom_contype[g] == m1.geom_conaffinity[g] == 0
  masses0 = {m0.body(b).name[len("robot/"):]: m0.body_mass[b] for b in range(m0.nbody)
             if m0.body(b).name.startswith("robot/")}
  for b in range(1, m1.nbody):
    assert masses0[m1.body(b).name] == m1.body_mass[b]

