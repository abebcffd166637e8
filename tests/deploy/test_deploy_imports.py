"""The deploy runtime imports numpy, onnxruntime and omnistair.perception only: no torch, mujoco or mjlab."""

import subprocess
import sys


def test_deploy_runtime_imports_without_heavy_packages():
  code = (
    "import sys\n"
    "for name in ('torch', 'mujoco', 'mjlab', 'mujoco_lidar', 'warp', 'omnistair.sim', 'omnistair.tasks',\n"
    "             'omnistair.recon', 'omnistair.terrain'):\n"
    "  sys.modules[name] = None  # any import of these now raises ImportError\n"
    "import omnistair.deploy.metadata, omnistair.deploy.observations, omnistair.deploy.policy\n"
    "import omnistair.deploy.kinematics, omnistair.deploy.supervisor, omnistair.deploy.commands\n"
    "import omnistair.deploy.odometry, omnistair.deploy.perception, omnistair.deploy.controller\n"
    "import omnistair.deploy.messages\n"
    "print('ok')\n"
  )
  r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
  assert r.returncode == 0, r.stderr
  assert r.stdout.strip() == "ok"
