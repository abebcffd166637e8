"""deploy sim's --video / --record / --view flags and deploy view: bad values are one line, exit 2 (the run
itself is tested in tests/sim/test_video.py and test_browser_view.py)."""

import subprocess
import sys

import pytest

EXAMPLE = "omnistair/assets/policies/unitree_rl_lab_g1_velocity"


def _cli(*args):
  return subprocess.run([sys.executable, "-m", "omnistair.cli.main", *args], capture_output=True, text=True,
                        timeout=120)


@pytest.mark.parametrize("args, want", [
  (("deploy", "sim", "--policy", EXAMPLE, "--video", "run.avi"), "--video run.avi: the file must end in .mp4"),
  (("deploy", "sim", "--policy", EXAMPLE, "--record", "run.json"), "--record run.json: the file must end in .npz"),
  (("deploy", "sim", "--policy", EXAMPLE, "--view", "--port", "0"), "--port must be in 1..65535, got 0"),
  (("deploy", "view", "--run", "does_not_exist.npz"), "does_not_exist.npz"),
])
def test_bad_values_are_one_line(args, want):
  r = _cli(*args)
  assert r.returncode == 2, r.stderr
  lines = r.stderr.strip().splitlines()
  assert len(lines) == 1 and want in lines[0] and "Traceback" not in r.stderr
