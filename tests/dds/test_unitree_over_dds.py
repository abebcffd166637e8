"""Unitree's G1 velocity policy (the unitree_rl_lab folder the repo ships) on the wire: `deploy bridge` (the
simulated G1 with the folder's gains and physics) and `deploy run --policy FOLDER` (the controller) on loopback.

The run starts first and waits for ``rt/lowstate``; its ``--stand-at`` / ``--walk-at`` count from the first
robot state, i.e. from the bridge's simulated time 0. Where the distance comes from: the bridge's JSON
``base_xy``, the true pelvis position (the physics) when the bridge ends, which it does by itself
(``--seconds``) while the robot still walks; the run's odometry drifts, its timeline holds no true pose.
"""

import json
import signal
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_dds_loopback import REHEARSAL_STATE_TIMEOUT_MS, Proc, timeline  # noqa: E402

EXAMPLE = str(Path(__file__).resolve().parents[2] / "omnistair/assets/policies/unitree_rl_lab_g1_velocity")
STATE_TIMEOUT_MS = REHEARSAL_STATE_TIMEOUT_MS
"""250 ms, as the suite's other long runs, instead of the robot's 20 ms (tested on its own in test_dds_loopback).
Seen on this 2-core machine at load 6 to 9: with 20 ms and both processes under SCHED_RR (root), no trip in 10 runs;
without real-time priority the 20 ms tripped during the ramp in 4 of 4 runs (states 21.5 to 50 ms old), and one
such stall in a 9 s walk sends the robot to damping (it falls) and fails the distance."""
WALK_AT = 3.0
"""Walk request (s after the first state): the ramp (2.5 s) is done, the robot still on the gantry."""
GANTRY_S = "3.5"
"""The bridge's gantry lets go 3.5 s after the first command with stiffness: 0.5 s into the walk. On the
training gains alone (hold) the G1 does not stand for long (as in deploy sim, whose ramp is 0.5 s for that
reason): with the bridge's default gantry (3 s) and the walk at 4 s it fell 0.4 s into the walk (tilt > 50 deg,
2 of 2 runs), and without a walk it fell in hold 1.3 s after the release. So the policy starts on the gantry, as
on the robot (hang, stand, walk, lower)."""


def _run_and_bridge(tmp_path, d: str, bridge_s: float, *bridge_args) -> tuple[dict, dict, list[dict]]:
  """The controller (walk at WALK_AT, 0.5 m/s) and a bridge that ends by itself after ``bridge_s``; the run is
  ended (SIGTERM) once the bridge is gone. The run's and the bridge's JSON and the run's timeline."""
  run = Proc(tmp_path, "run", "deploy", "run", "--policy", EXAMPLE, "--maps", "raw", "--stand-at", "0",
             "--walk-at", str(WALK_AT), "--vx", "0.5", "--seconds", "90", "--state-timeout-ms", STATE_TIMEOUT_MS,
             "--domain-id", d, "--out", str(tmp_path / "run"), "--json")
  bridge = None
  try:
    run.wait_stderr("waiting for rt/lowstate", 60)
    bridge = Proc(tmp_path, "bridge", "deploy", "bridge", "--policy", EXAMPLE, "--terrain-spec", str(_flat(tmp_path)),
                  "--domain-id", d, "--seconds", str(bridge_s), "--gantry-s", GANTRY_S, "--json", *bridge_args)
    brc, bout, berr = bridge.finish(bridge_s + 60)
    assert run.p.poll() is None, run.err.read_text()[-3000:]
    run.p.send_signal(signal.SIGTERM)  # the controller sends damping, then ends
    rc, out, err = run.finish()
  finally:
    run.kill()
    if bridge is not None:
      bridge.kill()
  assert rc == 0 and brc == 0, err[-3000:] + berr[-3000:]
  return json.loads(out), json.loads(bout), timeline(tmp_path / "run" / "timeline.csv")


def _flat(tmp_path: Path) -> Path:
  p = tmp_path / "flat.yaml"
  p.write_text("name: flat\nfeatures: []\n")
  return p


@pytest.mark.slow
def test_unitree_policy_walks_over_dds(tmp_path, domain_id):
  """The example walks over DDS: policy mode from the walk request until the bridge ends (9 s later), at least
  2 m forward (0.5 m/s: ~4 m if tracked; deploy sim walks 9.4 m in 20 s), no fall; the only fault is the
  robot's state or odometry stopping when the bridge ends (whichever limit is shorter)."""
  bridge_s = WALK_AT + 9.0
  res, b, rows = _run_and_bridge(tmp_path, str(domain_id + 3), bridge_s)
  assert res["modes_reached"][:5] == ["wait", "damping", "ramp", "hold", "policy"], res["transitions"]
  assert sum(res["faults"].values()) == 1 and set(res["faults"]) <= {"state_stale", "odom_stale"}, res["transitions"]
  fault = [tr for tr in res["transitions"] if tr["cause"].startswith("fault")]
  # the fault came when the bridge ended (its states and odometry stopped), not during the walk
  assert fault[0]["t"] >= res["first_state_s"] + bridge_s - 0.3, res["transitions"]
  walking = [r for r in rows if r["mode"] in ("policy", "policy_halt")]
  assert walking and all(float(r["cmd_vx"]) == pytest.approx(0.5) for r in walking if r["mode"] == "policy")
  assert b["fell_at"] is None and b["error"] is None and b["lowcmd_bad_crc"] == 0, b
  assert b["gantry_released_s"] is not None and b["gantry_released_s"] < 4.5  # ~3.5 s: then 8.5 s walked free
  x, y = b["base_xy"]  # started at (0, 0), heading +x
  print(f"walked over DDS: x {x:.2f} m, y {y:.2f} m in {bridge_s - WALK_AT:.1f} s of walk "
        f"(policy ticks {res['policy_ticks']}, deadline misses {res['deadline_misses']}; bridge late steps "
        f"{b['late_steps']}, max lag {b['max_lag_ms']:.1f} ms)")
  assert x >= 2.0 and abs(y) < 1.0, b


@pytest.mark.slow
def test_unitree_policy_stopped_odometry_gives_damping(tmp_path, domain_id):
  """The supervisor's faults fire with the example: walking, the bridge's odometry stops (``stop-odometry``):
  odom_stale, damping (from then on a zero command)."""
  fault_at = WALK_AT + 2.0  # 1.5 s after the gantry let go
  res, b, rows = _run_and_bridge(tmp_path, str(domain_id + 4), fault_at + 2.0, "--fault", f"stop-odometry@{fault_at}")
  assert "policy" in res["modes_reached"], res["transitions"]
  assert res["faults"] == {"odom_stale": 1} and res["final_mode"] == "damping", res["transitions"]
  to_damping = [tr for tr in res["transitions"] if tr["to"] == "damping" and "odom_stale" in tr["cause"]]
  assert len(to_damping) == 1 and to_damping[0]["from"] in ("policy", "policy_halt"), res["transitions"]
  t_fault = res["first_state_s"] + fault_at
  assert t_fault - 0.1 <= to_damping[0]["t"] <= t_fault + 1.0, res["transitions"]  # 100 ms limit + lag
  after = [r for r in rows if float(r["t"]) > to_damping[0]["t"] + 0.02]
  assert after and all(r["mode"] == "damping" for r in after)
