"""`loco train|eval|export` and `bench loco` with --json: stdout is one strict JSON document (mjlab's
tables, Warp's module loads and rsl_rl's printed networks go to stderr). Slow: builds mjlab envs.

One checkpoint, trained one iteration, serves the whole module.
"""

import os
import subprocess
import sys

import pytest
from contract_checks import strict_json

pytestmark = pytest.mark.slow
TASK = "Omnistair-Stairs-Unitree-G1"


def omnistair(*args: str, code: int = 0) -> subprocess.CompletedProcess:
  env = dict(os.environ)
  env.pop("OMNISTAIR_DEBUG", None)
  env.pop("MJLAB_WARP_QUIET", None)  # Warp as verbose as mjlab leaves it: its lines must reach stderr only
  r = subprocess.run([sys.executable, "-m", "omnistair.cli.main", *args], capture_output=True, text=True,
                     timeout=1200, env=env)
  assert r.returncode == code, r.stderr[-3000:]
  return r


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
  """(checkpoint path, `loco train --json` result) of a one-iteration run on 2 envs."""
  out = tmp_path_factory.mktemp("loco")
  r = omnistair("loco", "train", "--num-envs", "2", "--max-iterations", "1", "--num-steps-per-env", "2",
                "--device", "cpu", "--log-dir", str(out / "run"), "--json")
  doc = strict_json(r.stdout)
  assert r.stdout.count("\n") == 1  # --json: one line
  assert "Module " in r.stderr or "Active" in r.stderr  # what used to be on stdout is on stderr
  return doc["checkpoint"], doc, out


def test_train_json(trained):
  ckpt, doc, _ = trained
  assert doc["task"] == TASK and doc["iterations"] == 1 and ckpt.endswith("model_0.pt")


def test_eval_json(trained):
  ckpt, _, out = trained
  r = omnistair("loco", "eval", "--checkpoint", ckpt, "--heights", "0.1", "--duration-s", "0.2",
                "--settle-s", "0.1", "--device", "cpu", "--out-dir", str(out / "eval"), "--no-plots", "--json")
  doc = strict_json(r.stdout)
  assert doc["policy"] == ckpt and set(doc["safe_stepping"]) == {
    f"{d}_{k}" for d in ("forward", "backward", "lateral") for k in ("ascent", "descent")}


def test_export_json(trained):
  ckpt, _, out = trained
  r = omnistair("loco", "export", "--checkpoint", ckpt, "--out", str(out / "policy.onnx"), "--json")
  doc = strict_json(r.stdout)
  assert doc["onnx"] == str(out / "policy.onnx") and doc["inputs"] == ["obs", "actor_map"]


def test_bench_loco_json_records_the_machine():
  r = omnistair("bench", "loco", "--num-envs", "2", "--steps", "2", "--warmup", "1", "--chunk", "1",
                "--device", "cpu", "--json")
  doc = strict_json(r.stdout)
  assert doc["steps_per_s"] > 0 and doc["stock_steps_per_s"] > 0
  assert doc["machine"]["threads"] == doc["threads"] == 1 and doc["machine"]["cpu_model"]
  assert "bench loco: " in r.stderr


def test_a_checkpoint_of_another_task_is_a_one_line_error(trained):
  ckpt, _, out = trained
  r = omnistair("loco", "export", "--checkpoint", ckpt, "--task", "Mjlab-Velocity-Flat-Unitree-G1",
                "--out", str(out / "other.onnx"), code=2)
  assert r.stdout == "" and "Traceback" not in r.stderr
  assert r.stderr.splitlines()[-1].startswith(
    f"omnistair loco export: error: --checkpoint {ckpt}: does not fit task Mjlab-Velocity-Flat-Unitree-G1")


def test_an_unknown_task_lists_the_registered_ones():
  r = omnistair("bench", "loco", "--task", "Omnistair-Stairs-Unitree-G2", code=2)
  err = r.stderr.splitlines()[-1]
  assert err.startswith("omnistair bench loco: error: unknown task 'Omnistair-Stairs-Unitree-G2' (did you mean "
                        "'Omnistair-Stairs-Unitree-G1'?); registered tasks: ")
  assert "Mjlab-Velocity-Rough-Unitree-G1" in err and r.stdout == ""


def test_the_cli_names_every_registered_stair_task():
  import omnistair.tasks
  from omnistair.cli.loco import STAIR_TASKS

  assert set(STAIR_TASKS) == set(omnistair.tasks.TASK_IDS)
