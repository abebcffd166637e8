"""Closed-loop sim2sim: the physics model the controller drives, a deterministic lockstep run, the CLI."""

import json
import math
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from g1_policy import g1_values, write_policy
from omnistair.deploy.messages import JointCommand
from omnistair.deploy.policy import PolicyRunner
from omnistair.sim.closed_loop import ClosedLoopCfg, ClosedLoopSim
from omnistair.sim.g1_physics import PhysicsG1, build_physics_model
from omnistair.sim.deploy_eval import flight
from omnistair.terrain.spec import TerrainSpec

FLAT = TerrainSpec((), name="flat")


def test_physics_model_carries_the_policys_actuators_armature_and_contacts(policy_file):
  spec = PolicyRunner(policy_file).spec
  m = build_physics_model(spec, FLAT)
  assert m.opt.timestep == 0.005 and m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
  assert (m.opt.iterations, m.opt.ls_iterations, m.opt.ccd_iterations) == (10, 20, 500)
  for n, kp, kd, eff, arm in zip(spec.joint_names, spec.stiffness, spec.damping, spec.effort_limit, spec.armature):
    a = m.actuator(n)
    assert a.gainprm[0] == kp and a.biasprm[1] == -kp and a.biasprm[2] == -kd
    assert list(a.forcerange) == [-eff, eff] and m.actuator_ctrllimited[a.id] == 0
    assert m.dof_armature[m.joint(n).dofadr[0]] == arm
  geoms = g1_values()["deploy.physics"]["robot_geoms"]
  for g in range(m.ngeom):
    if m.geom_bodyid[g] == 0:
      continue
    name = m.geom(g).name
    if name in geoms:
      assert (m.geom_contype[g], m.geom_condim[g], m.geom_priority[g]) == (1, geoms[name]["condim"],
                                                                            geoms[name]["priority"])
    else:  # visual meshes collide with nothing
      assert m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0


def test_terrain_always_collides(policy_file):
  """Every build keeps the terrain's contacts (an earlier build matched geoms by the id() of MjSpec wrappers,
  which Python reuses: now and then the ground lost its collision and the robot fell through it)."""
  spec = PolicyRunner(policy_file).spec
  for k in range(10):
    terrain = flight(0.1 + 0.01 * k, 0.3, k % 2 == 1)  # ground + 6 treads (+ a landing): 58 of 60 such
    m = build_physics_model(spec, terrain)              # builds lost at least one, the old way
    world = np.flatnonzero(m.geom_bodyid == 0)
    assert len(world) >= 7 and (m.geom_contype[world] == 1).all() and (m.geom_conaffinity[world] == 1).all()
  robot = PhysicsG1(m)
  robot.reset(np.array([0.0, 0.0, 0.80]), np.array([1.0, 0, 0, 0]), PolicyRunner(policy_file).default_pose)
  robot.step(20)
  assert robot.data.ncon > 0 and robot.base_pose()[0][2] > 0.6


def test_placement_puts_the_lowest_sole_5_mm_above_the_terrain_under_the_soles(policy_file):
  spec = PolicyRunner(policy_file).spec
  q = PolicyRunner(policy_file).default_pose
  robot = PhysicsG1(build_physics_model(spec, FLAT))
  robot.place(FLAT, (1.0, -2.0), math.pi / 2, q)
  pos, quat = robot.base_pose()
  assert robot.sole_positions()[:, 2].min() == pytest.approx(0.005, abs=1e-9)  # flat ground at z = 0
  assert pos[:2].tolist() == [1.0, -2.0] and quat == pytest.approx([math.sqrt(0.5), 0, 0, math.sqrt(0.5)])
  np.testing.assert_array_equal(robot.state().joint_pos, q)
  step = flight(0.1, 0.3, True)  # the descent starts on its top landing, 6 risers up
  robot.place(step, (0.0, 0.0), 0.0, q)
  assert robot.sole_positions()[:, 2].min() == pytest.approx(0.6 + 0.005, abs=1e-9)


def test_pd_law_from_the_latest_command(policy_file):
  spec = PolicyRunner(policy_file).spec
  robot = PhysicsG1(build_physics_model(spec, FLAT))
  robot.reset(np.array([0.0, 0.0, 1.5]), np.array([1.0, 0, 0, 0]), None)  # in the air, joints at 0
  n = len(robot.joint_names)
  q = np.full(n, 0.1)
  kp, kd = np.full(n, 10.0), np.full(n, 0.5)
  robot.apply(JointCommand(q, np.zeros(n), kp, kd, np.zeros(n)))
  mujoco.mj_forward(robot.model, robot.data)
  s = robot.state()
  want = np.clip(kp * (q - s.joint_pos) - kd * s.joint_vel, -robot.model.actuator_forcerange[:, 1],
                 robot.model.actuator_forcerange[:, 1])
  np.testing.assert_allclose(robot.data.actuator_force[robot._act], want, atol=1e-9)
  robot.apply(JointCommand.damping(n, 3.0))  # damping: no stiffness
  robot.step(2)
  s = robot.state()
  np.testing.assert_allclose(robot.data.actuator_force[robot._act], -3.0 * s.joint_vel, atol=1e-9)


def _run(policy, maps="gt", seconds=1.2, **kw):
  sim = ClosedLoopSim(policy, FLAT, ClosedLoopCfg(seconds=seconds, maps=maps, **kw))
  run = sim.run()
  return sim, run, sim.summary(run)


def test_lockstep_run_goes_through_the_start_up_and_is_deterministic(policy_file):
  sim, run, res = _run(policy_file, "raw")
  assert res["ticks"] == 60 and res["falls"] == 0
  assert [(t["from"], t["to"]) for t in res["transitions"]] == [
    ("wait", "damping"), ("damping", "ramp"), ("ramp", "hold"), ("hold", "policy")]
  assert res["transitions"][3]["t"] == pytest.approx(0.6)
  assert res["policy_ticks"] == 30 and res["stage_ms"]["policy"]["n"] == 30
  assert res["perception"]["fused_frames"] == 12  # 10 Hz clouds, each with a pose at its stamp
  assert res["perception"]["clouds_without_pose"] == 0
  _, run2, res2 = _run(policy_file, "raw")
  np.testing.assert_array_equal(np.asarray(run.base_xy), np.asarray(run2.base_xy))
  assert res2["transitions"] == res["transitions"]


def test_a_fall_ends_the_run_and_is_counted(tmp_path):
  v = g1_values()
  v["deploy.joint_stiffness"] = [1.0] * 29  # too weak to stand
  v["deploy.joint_damping"] = [0.1] * 29
  _, run, res = _run(write_policy(tmp_path / "weak.onnx", v), "gt", seconds=4.0)
  assert res["falls"] == 1 and res["fell_at"] < 4.0 and res["ticks"] < 200
  assert res["fall_cause"].startswith(("pelvis", "tilted")) and res["policy_ticks"] == 0  # fell while ramping


def _cli(*args):
  return subprocess.run([sys.executable, "-m", "omnistair.cli.main", *args], capture_output=True, text=True)


def test_cli_json_is_one_strict_document(policy_file, tmp_path):
  r = _cli("deploy", "sim", "--policy", policy_file, "--seconds", "0.4", "--maps", "raw", "--out", str(tmp_path),
           "--json")
  assert r.returncode == 0, r.stderr
  doc = json.loads(r.stdout)  # the whole of stdout
  assert doc["ticks"] == 20 and doc["maps"] == "raw" and doc["terrain"] == "demo"
  assert set(doc["stage_ms"]) == {"extraction", "egau", "policy", "tick"} and doc["stage_ms"]["policy"]["p50"] is None
  rows = (tmp_path / "timeline.csv").read_text().splitlines()
  assert rows[0].startswith("t,mode,x,y,z,yaw") and len(rows) == 21 and rows[1].split(",")[1] == "damping"
  assert json.loads((tmp_path / "summary.json").read_text())["ticks"] == 20


@pytest.mark.parametrize("args,words", [
  (("--policy", "missing.onnx"), "missing.onnx: no such policy file"),
  (("--seconds", "0"), "--seconds must be > 0"),
  (("--maps", "gt", "--recon-model", "x.onnx"), "--recon-model is used by --maps egau only"),
  (("--terrain-spec", "nope.yaml"), "terrain spec file not found: nope.yaml"),
])
def test_cli_user_errors_are_one_line(policy_file, args, words):
  base = ["deploy", "sim", "--seconds", "0.2"] + ([] if "--policy" in args else ["--policy", policy_file])
  r = _cli(*base, *args)
  assert r.returncode == 2 and r.stdout == ""
  lines = r.stderr.strip().splitlines()
  assert len(lines) == 1 and lines[0].startswith("omnistair deploy sim: error: ") and words in lines[0]


def test_cli_policy_missing_a_key_names_it(tmp_path):
  path = write_policy(tmp_path / "p.onnx", drop=("deploy.joint_damping",))
  r = _cli("deploy", "sim", "--policy", path, "--seconds", "0.2")
  assert r.returncode == 2 and "'deploy.joint_damping'" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_realtime_keeps_pace_with_the_wall_clock(policy_file):
  _, run, res = _run(policy_file, "raw", seconds=0.5, realtime=True)  # fusion on the fusion thread
  assert res["ticks"] == 25 and run.wall_s >= 0.48 and res["perception"]["clouds"] == 5
