"""omnistair/assets/robots/g1_29dof.json (the robot half a unitree_rl_lab policy folder lacks) is what `loco
export` of the stair task writes: joints in SDK motor order, gains, limits, armature, physics, kinematics."""

import json

import onnxruntime as ort
import pytest

from omnistair.deploy.unitree_rl_lab import ROBOT_KEYS, load_robot_description

pytestmark = pytest.mark.slow


def test_robot_description_equals_the_stair_task_export(exported_policy):
  _, path = exported_policy
  meta = ort.InferenceSession(path).get_modelmeta().custom_metadata_map
  d = load_robot_description()
  for key, meta_key in ROBOT_KEYS.items():
    assert d[key] == json.loads(meta[meta_key]), key
