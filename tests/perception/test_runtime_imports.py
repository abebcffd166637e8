"""The perception runtime imports numpy (and numba) only: no torch, mujoco or mjlab."""

from import_checks import assert_imports_without


def test_perception_imports_without_heavy_packages():
  assert_imports_without(
    ("torch", "mujoco", "mjlab", "mujoco_lidar", "warp"),
    ("omnistair.grid", "omnistair.perception.rolling_map", "omnistair.perception.metrics",
     "omnistair.perception.frames", "omnistair.perception.local_map"),
    optional=("omnistair.perception.prob_map", "omnistair.perception.recon_onnx"))
