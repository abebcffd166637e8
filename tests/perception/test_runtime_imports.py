"""The perception runtime imports numpy (and numba) only: no torch, mujoco or mjlab."""

import subprocess
import sys


def test_perception_imports_without_heavy_packages():
  code = (
    "import sys\n"
    "for name in ('torch', 'mujoco', 'mjlab', 'mujoco_lidar', 'warp'):\n"
    "  sys.modules[name] = None  # any import of these now raises ImportError\n"
    "import omnistair.grid, omnistair.perception.rolling_map, omnistair.perception.metrics\n"
    "import omnistair.perception.frames, omnistair.perception.local_map\n"
    "import importlib.util\n"
    "for opt in ('omnistair.perception.prob_map', 'omnistair.perception.recon_onnx'):\n"
    "  if importlib.util.find_spec(opt):\n"
    "    importlib.import_module(opt)\n"
    "print('ok')\n"
  )
  r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
  assert r.returncode == 0, r.stderr
  assert r.stdout.strip() == "ok"
