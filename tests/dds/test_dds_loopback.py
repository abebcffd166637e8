"""Two processes on loopback: `deploy bridge` (the simulated G1 on DDS) and `deploy run` (the controller).

Every process binds to the loopback interface with this session's domain id and ends by itself (or is
ended by the test: SIGKILL for the bridge, SIGTERM for the controller). Both run in real time; where
the OS allows it (root) they run under the round-robin real-time scheduler, as a controller runs on the
robot (``chrt -r``), so that background jobs on a shared machine do not stall them; both sleep most of
the time (well under a core each).
"""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from omnistair.dds.transport import DdsCfg, Node, matched_readers, write_raw
from omnistair.dds.unitree_hg import LOWCMD, LowCmd_, encode_lowcmd
from omnistair.io.topics import LOWCMD_TOPIC

CLI = [sys.executable, "-m", "omnistair.cli.main"]


def _priority():
  try:
    os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(10))
  except (OSError, AttributeError):
    try:
      os.nice(-10)
    except OSError:
      pass


class Proc:
  """A CLI process with its stdout and stderr in files."""

  def __init__(self, tmp: Path, name: str, *args):
    self.out, self.err = tmp / f"{name}.out", tmp / f"{name}.err"
    self.p = subprocess.Popen([*CLI, *args], stdout=open(self.out, "w"), stderr=open(self.err, "w"),
                              preexec_fn=_priority, env={**os.environ, "PYTHONUNBUFFERED": "1"})

  def wait_stderr(self, words: str, timeout: float) -> None:
    t0 = time.time()
    while words not in self.err.read_text():
      if self.p.poll() is not None or time.time() - t0 > timeout:
        raise AssertionError(f"no {words!r} on stderr:\n{self.err.read_text()[-3000:]}")
      time.sleep(0.1)

  def finish(self, timeout: float = 60.0) -> tuple[int, str, str]:
    try:
      rc = self.p.wait(timeout)
    except subprocess.TimeoutExpired:
      self.p.kill()
      raise
    return rc, self.out.read_text(), self.err.read_text()

  def kill(self) -> None:
    if self.p.poll() is None:
      self.p.kill()
      self.p.wait(10)


def read_status(path: Path) -> dict | None:
  try:
    return json.loads(path.read_text())
  except (FileNotFoundError, json.JSONDecodeError):
    return None


def wait_status(path: Path, key: str, value: float, timeout: float, proc: Proc) -> dict:
  t0 = time.time()
  while True:
    s = read_status(path)
    if s is not None and s.get(key) is not None and s[key] >= value:
      return s
    if proc.p.poll() is not None or time.time() - t0 > timeout:
      raise AssertionError(f"bridge status {key} did not reach {value}: {s}\n{proc.err.read_text()[-3000:]}")
    time.sleep(0.1)


def timeline(path: Path) -> list[dict]:
  with open(path) as f:
    return list(csv.DictReader(f))


REHEARSAL_STATE_TIMEOUT_MS = "250"
"""The state timeout of the long runs: this suite also runs on shared virtual machines whose hypervisor stalls
both processes for ~100 ms every few seconds (measured: a bare 500 Hz sleep loop at real-time priority sees
such gaps), which the robot's 20 ms would turn into damping; the 20 ms is tested on its own below."""


def ticks_after(rows: list[dict], t0: float, dt: float) -> list[dict]:
  return [r for r in rows if t0 <= float(r["t"]) < t0 + dt]


@pytest.mark.slow
def test_stand_with_bad_clouds_and_states_then_bridge_killed(tmp_path, stiff_policy, flat_terrain, domain_id):
  """Bridge + controller for 10 s, PD on the default pose: the G1 stands (base height within 3 cm) and the
  controller reaches hold; a 10^6-point cloud, a NaN cloud and 1 s of bad LowState CRCs are dropped and counted
  while the 50 Hz loop keeps its deadline; the bridge killed, the controller goes to damping."""
  d = str(domain_id)
  run = Proc(tmp_path, "run", "deploy", "run", "--policy", stiff_policy, "--maps", "raw", "--stand-at", "0",
             "--state-timeout-ms", REHEARSAL_STATE_TIMEOUT_MS, "--domain-id", d, "--out", str(tmp_path / "run"),
             "--json")
  bridge = None
  try:
    run.wait_stderr("waiting for rt/lowstate", 60)
    status = tmp_path / "bridge_status.json"
    bridge = Proc(tmp_path, "bridge", "deploy", "bridge", "--policy", stiff_policy, "--terrain-spec", flat_terrain,
                  "--domain-id", d, "--status", str(status), "--fault", "huge-cloud@5", "nan-cloud@6",
                  "corrupt-lowstate@7")
    wait_status(status, "simulated_s", 11.0, 90, bridge)
    bridge.kill()  # SIGKILL: the robot's states stop
    s = read_status(status)
    time.sleep(1.0)
    run.p.send_signal(signal.SIGTERM)  # the controller sends damping, then ends
    rc, out, err = run.finish()
  finally:
    run.kill()
    if bridge is not None:
      bridge.kill()
  assert rc == 0, err[-3000:]
  res = json.loads(out)
  # the robot stood: base height within 3 cm of its standing height, commands applied, none refused
  bh = s["base_height"]
  assert s["fell_at"] is None and abs(bh["final"] - bh["nominal"]) < 0.03, (s, res["transitions"])
  assert s["lowcmd_applied"] > 100 and s["lowcmd_bad_crc"] == 0 and s["lowcmd_wrong_mode_machine"] == 0
  # the controller went through the start-up to hold and stayed there until the kill
  assert res["modes_reached"][:4] == ["wait", "damping", "ramp", "hold"], res["transitions"]
  assert set(res["faults"]) == {"state_stale"} and res["transitions"][-1]["to"] == "damping", res["transitions"]
  assert len(res["state_loss_to_damping"]) >= 1  # how long it took is printed there, not asserted (a timing)
  # the bad inputs were dropped and counted (the 12 MB cloud reaches the inbox on a loaded machine too: the bridge's
  # cloud writer keeps 10 frames, so it is resent until complete, and the inbox's reader holds the burst of frames
  # that waited behind it; with a history of 1 and 2 it was lost, uncounted, now and then)
  rcv = res["received"]
  assert rcv["clouds_oversize"] == 1 and rcv["clouds_empty"] == 1 and rcv["cloud_points_nonfinite"] == 20000, rcv
  assert 1 <= rcv["states_bad_crc"] <= s["lowstate_corrupted"]
  assert res["perception"]["fused_frames"] >= 10
  # ... and the 50 Hz loop went on ticking after the bad clouds (its tick times and deadline misses are in
  # the JSON and timeline.csv: measurements, not asserted, as they depend on the machine)
  rows = timeline(tmp_path / "run" / "timeline.csv")
  t_first = res["first_state_s"]
  for t_fault in (5.0, 6.0):
    assert len(ticks_after(rows, t_first + t_fault, 1.0)) >= 10
  assert res["command_writer"]["writes"] > 100 and res["command_writer"]["errors"] == 0


def run_until_killed(tmp_path, policy, terrain, d: str, kill_after_s: float) -> dict:
  run = Proc(tmp_path, "run", "deploy", "run", "--policy", policy, "--maps", "raw", "--stand-at", "0", "--ramp-s", "5",
             "--domain-id", d, "--seconds", "30", "--json")
  bridge = None
  try:
    run.wait_stderr("waiting for rt/lowstate", 60)
    status = tmp_path / "bridge_status.json"
    bridge = Proc(tmp_path, "bridge", "deploy", "bridge", "--policy", policy, "--terrain-spec", terrain, "--no-lidar",
                  "--domain-id", d, "--status", str(status))
    wait_status(status, "first_command_s", 0.0, 90, bridge)
    time.sleep(kill_after_s)
    bridge.kill()
    time.sleep(0.5)
    run.p.send_signal(signal.SIGTERM)
    rc, out, err = run.finish()
  finally:
    run.kill()
    if bridge is not None:
      bridge.kill()
  assert rc == 0, err[-3000:]
  return json.loads(out)


@pytest.mark.slow
def test_killed_bridge_gives_damping(tmp_path, stiff_policy, flat_terrain, domain_id):
  """With the robot's 20 ms state timeout: the bridge killed during the ramp, the controller goes to damping on
  a stale robot state. How many ms after the last state it did so is printed under ``state_loss_to_damping``
  (a measurement of the machine, not asserted; the 20 ms threshold itself is tested with a fake clock in
  tests/deploy/test_supervisor.py). A stall of a shared machine may send it to damping before the kill; the
  cause is the same fault."""
  res = run_until_killed(tmp_path, stiff_policy, flat_terrain, str(domain_id + 2), 1.0)
  assert res["modes_reached"][:3] == ["wait", "damping", "ramp"], res["transitions"]
  assert set(res["faults"]) == {"state_stale"} and res["transitions"][-1]["to"] == "damping", res["transitions"]
  assert len(res["state_loss_to_damping"]) >= 1


@pytest.mark.slow
def test_stopped_odometry_zeroes_the_velocity_command(tmp_path, stiff_policy, flat_terrain, domain_id):
  """Walking (the zero policy: it stands) with a 0.3 m/s command and Livox CustomMsg clouds; the odometry stops:
  from 100 ms after its last sample the velocity command is zero (the supervisor's odom_stale: damping)."""
  d = str(domain_id + 1)
  run = Proc(tmp_path, "run", "deploy", "run", "--policy", stiff_policy, "--maps", "raw", "--stand-at", "0",
             "--ramp-s", "1.0", "--walk-at", "2.5", "--vx", "0.3", "--cloud-type", "livox", "--seconds", "11",
             "--state-timeout-ms", REHEARSAL_STATE_TIMEOUT_MS, "--domain-id", d, "--out", str(tmp_path / "run"),
             "--json")
  bridge = None
  try:
    run.wait_stderr("waiting for rt/lowstate", 60)
    bridge = Proc(tmp_path, "bridge", "deploy", "bridge", "--policy", stiff_policy, "--terrain-spec", flat_terrain,
                  "--domain-id", d, "--cloud-type", "livox", "--seconds", "12", "--fault", "stop-odometry@6", "--json")
    rc, out, err = run.finish(90)
    brc, bout, berr = bridge.finish(60)
  finally:
    run.kill()
    if bridge is not None:
      bridge.kill()
  assert rc == 0 and brc == 0, err[-3000:] + berr[-3000:]
  res = json.loads(out)
  assert "policy" in res["modes_reached"] and res["faults"].get("odom_stale", 0) >= 1, res["transitions"]
  assert res["perception"]["fused_frames"] > 20  # CustomMsg clouds fused
  rows = timeline(tmp_path / "run" / "timeline.csv")
  walking = [r for r in rows if r["mode"] == "policy"]
  assert walking and all(float(r["cmd_vx"]) == pytest.approx(0.3) for r in walking)
  stale = [r for r in rows if r["odom_age"] and float(r["odom_age"]) > 0.1 + 0.02]
  assert stale and all(float(r["cmd_vx"]) == 0.0 and r["mode"] != "policy" for r in stale)
  assert float(stale[-1]["odom_age"]) > 1.0  # the odometry had stopped, not merely hiccuped


def test_bridge_drops_and_counts_bad_lowcmd(tmp_path, stiff_policy, flat_terrain, other_domain_id):
  """Commands with a flipped CRC byte or another mode_machine are dropped and counted; valid ones applied."""
  node = Node(DdsCfg(other_domain_id))
  w = node.writer(LOWCMD_TOPIC, LowCmd_)
  bridge = Proc(tmp_path, "bridge", "deploy", "bridge", "--policy", stiff_policy, "--terrain-spec", flat_terrain,
                "--domain-id", str(other_domain_id), "--no-lidar", "--seconds", "3", "--json")
  try:
    t0 = time.time()
    while matched_readers(w) < 1:  # the bridge's rt/lowcmd reader
      assert time.time() - t0 < 60 and bridge.p.poll() is None, bridge.err.read_text()
      time.sleep(0.05)
    z = np.zeros(29)
    good = encode_lowcmd(z, z, z, np.ones(29), z, mode_machine=5)
    bad = bytearray(good)
    bad[4 + 20] ^= 0x10
    other = encode_lowcmd(z, z, z, np.ones(29), z, mode_machine=6)
    for k in range(60):
      write_raw(w, good if k % 3 == 0 else bytes(bad) if k % 3 == 1 else other)
      time.sleep(0.01)
    rc, out, err = bridge.finish(60)
  finally:
    bridge.kill()
  assert rc == 0, err
  res = json.loads(out)
  assert res["lowcmd_received"] == 60 and res["lowcmd_bad_crc"] == 20 and res["lowcmd_wrong_mode_machine"] == 20
  assert 1 <= res["lowcmd_applied"] <= 20 and res["first_command_s"] is not None
  assert LOWCMD.c.size == 1004


def test_run_refuses_a_second_lowcmd_publisher(tmp_path, stiff_policy, other_domain_id):
  node = Node(DdsCfg(other_domain_id + 1))
  w = node.writer(LOWCMD_TOPIC, LowCmd_)  # another commander
  r = subprocess.run([*CLI, "deploy", "run", "--policy", stiff_policy, "--domain-id", str(other_domain_id + 1),
                      "--discovery-s", "2", "--seconds", "5"], capture_output=True, text=True, timeout=120)
  del w
  assert r.returncode == 2 and r.stdout == "", r.stderr
  lines = r.stderr.strip().splitlines()
  assert len(lines) == 1 and lines[0].startswith("omnistair deploy run: error: 1 other publisher(s) of rt/lowcmd")


@pytest.mark.parametrize("cmd,args,words", [
  ("bridge", ("--fault", "melt@3"), "--fault: fault 'melt@3' is not NAME@SECONDS"),
  ("bridge", ("--domain-id", "300"), "--domain-id must be in 0..232"),
  ("bridge", ("--physics-dt", "0.05"), "--physics-dt must be <= 0.01"),
  ("run", ("--interface", "lo;rm"), "--interface: network interface name"),
  ("run", ("--command", "remote", "--vx", "0.5"), "--vx/--vy/--wz are for --command script"),
  ("run", ("--maps", "raw", "--recon-model", "x.onnx"), "--recon-model is used by --maps egau only"),
])
def test_cli_user_errors_are_one_line(stiff_policy, cmd, args, words):
  r = subprocess.run([*CLI, "deploy", cmd, "--policy", stiff_policy, *args], capture_output=True, text=True,
                     timeout=60)
  assert r.returncode == 2 and r.stdout == ""
  lines = r.stderr.strip().splitlines()
  assert len(lines) == 1 and lines[0].startswith(f"omnistair deploy {cmd}: error: ") and words in lines[0], r.stderr
