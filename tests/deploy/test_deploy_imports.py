"""The deploy runtime imports numpy, onnxruntime and omnistair.perception only: no torch, mujoco or mjlab."""

from import_checks import assert_imports_without


def test_deploy_runtime_imports_without_heavy_packages():
  assert_imports_without(
    ("torch", "mujoco", "mjlab", "mujoco_lidar", "warp", "omnistair.sim", "omnistair.tasks", "omnistair.recon",
     "omnistair.terrain"),
    tuple(f"omnistair.deploy.{m}" for m in ("metadata", "observations", "policy", "kinematics", "supervisor",
                                            "commands", "odometry", "perception", "controller", "messages", "motors",
                                            "report")))
