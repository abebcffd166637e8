"""Write omnistair/assets/robots/g1_29dof.json: the robot half of a stair-task policy export.

A policy folder of unitree_rl_lab's (``exported/policy.onnx`` + ``params/deploy.yaml``) says how the policy
observes and acts, not what the robot is. The onboard runtime and the sim2sim physics take the rest from this
file: the G1's joints in SDK motor order (= the MJCF's), torque limits, armature, joint ranges, the training
physics and the sole kinematics, and the stair task's PD gains (held joints of a policy with fewer joints).
Everything is read through the exporter (:func:`omnistair.tasks.policy_metadata.policy_metadata`) from the env
that ``Omnistair-Stairs-Unitree-G1`` builds, so it equals what ``omnistair loco export`` writes
(tests/deploy/test_robot_description_slow.py).

  .venv/bin/python scripts/g1_description.py [--out omnistair/assets/robots/g1_29dof.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

TASK = "Omnistair-Stairs-Unitree-G1"


def description() -> dict:
  """The robot description of the stair task's G1, from a one-env CPU build of the task."""
  import omnistair.tasks  # noqa: F401  (registers the tasks)
  from omnistair.deploy.unitree_rl_lab import ROBOT_KEYS
  from omnistair.tasks.policy_metadata import policy_metadata
  from omnistair.tasks.tools import make_env

  env = make_env(TASK, 1, "cpu")
  try:
    meta = policy_metadata(env, TASK)
  finally:
    env.close()
  d = {"robot": "unitree_g1_29dof", "source": f"omnistair loco export of {TASK} (scripts/g1_description.py)"}
  d.update({k: json.loads(meta[v]) for k, v in ROBOT_KEYS.items()})
  return d


def main() -> None:
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  default = Path(__file__).resolve().parents[1] / "omnistair/assets/robots/g1_29dof.json"
  ap.add_argument("--out", type=Path, default=default)
  args = ap.parse_args()
  args.out.write_text(json.dumps(description(), indent=1) + "\n")
  print(f"wrote {args.out}")


if __name__ == "__main__":
  main()
