"""`omnistair deploy eval` runs Unitree's blind G1 velocity policy (the shipped unitree_rl_lab folder) on one short
riser and reports every key of Fig. 5 (a)'s table (not the numbers: they are in docs/results.md)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

EXAMPLE = Path(__file__).resolve().parents[2] / "omnistair/assets/policies/unitree_rl_lab_g1_velocity"
ROW_KEYS = {"height", "steps", "hazards", "riser_collisions", "edge_landings", "safe_rate", "fell", "fell_at",
            "mean_speed", "command_speed", "command_applied", "distance_m", "displacement_m"}


def test_deploy_eval_runs_the_unitree_example():
  r = subprocess.run([sys.executable, "-m", "omnistair.cli.main", "deploy", "eval", "--policy", str(EXAMPLE),
                      "--maps", "gt", "--heights", "0.1", "--duration-s", "1.0", "--settle-s", "0.2", "--json"],
                     capture_output=True, text=True, timeout=600)
  assert r.returncode == 0, r.stderr
  doc = json.loads(r.stdout)
  cases = doc["safe_stepping"]["gt"]
  assert set(cases) == {f"{d}_{k}" for d in ("forward", "backward", "lateral") for k in ("ascent", "descent")}
  for rows in cases.values():
    assert len(rows) == 1 and ROW_KEYS <= set(rows[0])
  # the trained command ranges (vx [-0.5, 1.0], vy [-0.3, 0.3]) clamp backward 0.7 and lateral 0.5 m/s
  assert cases["forward_ascent"][0]["command_applied"] == pytest.approx([0.7, 0.0])
  assert cases["backward_ascent"][0]["command_applied"] == pytest.approx([-0.5, 0.0])
  assert cases["lateral_ascent"][0]["command_applied"] == pytest.approx([0.0, 0.3])
  assert set(doc["summary"]["gt"]) >= {"cases", "steps", "hazards", "safe_rate", "falls"}
  assert doc["summary"]["gt"]["cases"] == 6
