"""The safe-stepping harness with perception in the loop (footstep rule, cases, CLI) and `bench deploy`."""

import json
import math
import subprocess
import sys

import numpy as np

from omnistair.deploy.messages import JointCommand
from omnistair.deploy.policy import PolicyRunner
from omnistair.sim.deploy_eval import DIRECTIONS, FLIGHT_START, flight
from omnistair.sim.footsteps import FootstepCounter, SoleRule, sole_points
from omnistair.sim.g1_physics import PhysicsG1, build_physics_model
from omnistair.terrain.heights import height_at
from omnistair.terrain.spec import Box, TerrainSpec


def test_sole_points_cover_the_sole_rectangle():
  pts = sole_points(np.array([1.0, 2.0, 0.0]), math.pi / 2, SoleRule())
  assert pts.shape == (21, 2)
  # turned by 90 deg: the sole's length runs along world y
  np.testing.assert_allclose(pts[:, 1].min(), 2.0 - 0.10, atol=1e-12)
  np.testing.assert_allclose(pts[:, 0].max(), 1.0 + 0.035, atol=1e-12)


def _drop(policy_file, terrain, x=0.0, y=0.0):
  """The G1 at the default pose with PD, soles 2 cm above the terrain under the feet, simulated 1 s."""
  r = PolicyRunner(policy_file)
  robot = PhysicsG1(build_physics_model(r.spec, terrain))
  runner = PolicyRunner(policy_file, robot_joint_names=robot.joint_names)
  q = runner.default_pose
  robot.reset(np.array([x, y, 1.0]), np.array([1.0, 0, 0, 0]), q)
  soles = robot.sole_positions()
  ground = float(height_at(terrain, soles[:, 0], soles[:, 1]).max())
  robot.reset(np.array([x, y, 1.0 + ground + 0.02 - soles[:, 2].min()]), np.array([1.0, 0, 0, 0]), q)
  n = len(q)
  robot.apply(JointCommand(q, np.zeros(n), runner.stiffness * 4, runner.damping * 4, np.zeros(n)))
  counter = FootstepCounter(robot.model, terrain)
  for _ in range(50):
    counter.update(robot.data, True)
    robot.step(4)
  return counter


def test_flat_landing_is_two_safe_footsteps(policy_file):
  c = _drop(policy_file, TerrainSpec((), name="flat"))
  assert c.steps.tolist() == [1, 1] and c.hazards.sum() == 0


def test_landing_half_over_an_edge_is_hazardous(policy_file):
  # a 0.1 m box under the left foot only (y from 0 to 1), its -x edge 2 cm ahead of the sole site (x = 0.039):
  # 4 of the sole's 7 rows of points overhang it (57 % > 50 %)
  feet = _drop(policy_file, TerrainSpec((), name="flat"))
  box = Box(center=(0.039 + 0.02 + 1.0, 0.5), size=(2.0, 1.0), height=0.1)
  c = _drop(policy_file, TerrainSpec((box,), name="edge"))
  assert c.edge[0] >= 1 and c.hazards[0] >= 1  # the left foot (y = +0.12) landed on the edge
  assert c.edge[1] == 0 and feet.edge.sum() == 0


def test_eval_flights_start_one_metre_ahead():
  up, down = flight(0.15, 0.3, False), flight(0.15, 0.3, True)
  np.testing.assert_allclose(height_at(up, np.array([0.0, FLIGHT_START + 0.05]), np.zeros(2)), [0.0, 0.15])
  np.testing.assert_allclose(height_at(down, np.array([0.0, FLIGHT_START + 0.05]), np.zeros(2)), [0.9, 0.75])
  # each direction's start heading turns its command into +x travel
  for vx, vy, yaw in DIRECTIONS.values():
    assert math.cos(yaw) * vx - math.sin(yaw) * vy > 0.4


def _cli(*args):
  return subprocess.run([sys.executable, "-m", "omnistair.cli.main", *args], capture_output=True, text=True)


def test_cli_eval_json_and_files(policy_file, tmp_path):
  r = _cli("deploy", "eval", "--policy", policy_file, "--maps", "gt", "--heights", "0.1", "--duration-s", "0.6",
           "--settle-s", "0.1", "--out-dir", str(tmp_path), "--json")
  assert r.returncode == 0, r.stderr
  doc = json.loads(r.stdout)
  cases = doc["safe_stepping"]["gt"]
  assert set(cases) == {f"{d}_{k}" for d in ("forward", "backward", "lateral") for k in ("ascent", "descent")}
  assert doc["summary"]["gt"]["cases"] == 6 and cases["forward_ascent"][0]["height"] == 0.1
  assert (tmp_path / "deploy_eval.json").exists() and (tmp_path / "safe_stepping.png").exists()


def test_cli_eval_user_errors(policy_file):
  r = _cli("deploy", "eval", "--policy", policy_file, "--duration-s", "1", "--settle-s", "2")
  assert r.returncode == 2 and "--settle-s (2.0) must be shorter than --duration-s (1.0)" in r.stderr


def test_cli_bench_json_records_the_machine(policy_file):
  r = _cli("bench", "deploy", "--policy", policy_file, "--minutes", "0.02", "--json")
  assert r.returncode == 0, r.stderr
  doc = json.loads(r.stdout)
  assert doc["machine"]["cpu_model"] and doc["machine"]["threads"] == 1
  assert set(doc["models"]) == {"float", "int8"}
  for m in doc["models"].values():
    assert m["ticks"] == 60 and m["policy_ticks"] > 0 and m["tick_ms"]["p99"] is not None
