"""A simulated G1 on the wire: the deploy physics (MuJoCo) behind the real robot's DDS interface.

``omnistair deploy bridge`` runs the G1 of ``deploy sim`` (:mod:`omnistair.sim.g1_physics`: the policy's
MJCF, actuators, armature, contacts and solver options) in real time and talks exactly as the robot
and its ROS 2 nodes do:

* ``rt/lowstate`` (``unitree_hg::msg::dds_::LowState_``) after every physics step (``physics_dt``,
  0.002 s: the G1's 500 Hz low-level loop; the policy trains at 0.005 s): ``tick`` in ms, a fixed
  ``mode_machine``, joint encoders in motor order, the IMU of the model's ``imu_in_pelvis`` site
  (orientation, gyro, accelerometer), estimated torques, the CRC;
* ``rt/lowcmd`` read before every physics step: the newest command whose CRC checks and whose
  ``mode_machine`` is the robot's is applied (PD law ``tau = tau_ff + kp (q - q_j) + kd (dq - dq_j)``
  per joint, recomputed by MuJoCo at every step); a bad CRC or another ``mode_machine`` is dropped
  and counted, as the robot drops them. Until the first valid command the robot holds the default
  pose with the policy's gains; when commands stop, the last one stays;
* a gantry, as the real robot hangs on one while the controller starts: a spring-damper on the pelvis
  pose (:mod:`omnistair.sim.gantry`) holds it up through damping and the ramp, and is released
  ``gantry_s`` after the first command with stiffness (0: no gantry);
* the Mid-360 as ``sensor_msgs/PointCloud2`` (or Livox ``CustomMsg``) at 10 Hz in the sensor frame,
  self-filtered, cast on its own thread and ``MjData`` (:mod:`omnistair.sim.bridge_lidar`) so the 500 Hz
  loop does not wait for it;
* DLIO-like drifting odometry (``nav_msgs/Odometry`` of the pelvis) at 100 Hz.

Stamps are the wall clock at the simulated time (``t0 + t_sim``); the loop paces itself to the wall
clock and counts the steps it ran late. Faults can be injected at given times
(:mod:`omnistair.sim.bridge_faults`):
``stop-odometry`` (no more odometry), ``corrupt-lowstate`` (every other state's CRC flipped for 1 s),
``huge-cloud`` (one cloud of 10^6 points), ``nan-cloud`` (one cloud of NaN points).
"""

from __future__ import annotations

import math
import os
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from omnistair.dds.ros2_msgs import Odometry_, encode_odometry, encode_pointcloud2
from omnistair.dds.transport import DdsCfg, Node, take_raw, write_raw
from omnistair.dds.unitree_hg import LOWSTATE, LowCmd_, LowState_, decode_lowcmd, lowstate_image
from omnistair.dds.wire_topics import WireTopics
from omnistair.deploy.messages import JointCommand
from omnistair.deploy.motors import G1_JOINTS, motor_map
from omnistair.deploy.policy import PolicyModel, PolicyRunner, open_policy
from omnistair.deploy.report import percentiles
from omnistair.sim.bridge_faults import FaultSchedule
from omnistair.sim.bridge_lidar import LidarThread
from omnistair.sim.g1_physics import PhysicsG1, build_physics_model
from omnistair.sim.gantry import Gantry, GantryCfg
from omnistair.terrain.spec import TerrainSpec

CLOUD_WRITER_DEPTH = 10
"""History of the cloud writer (a ROS 2 publisher's default depth): a cloud stays resendable for 1 s of newer
frames; with keep-last 1 the next frame, 0.1 s later, pushed a large cloud still missing fragments at a reader
(a loaded machine: the reader's process stalled, its socket buffer overrun) out of the history, and it was lost."""
G1_MODE_MACHINE = 5
"""The ``mode_machine`` the bridge reports (a robot's own value identifies its hardware variant)."""


@dataclass(frozen=True)
class BridgeCfg:
  seconds: float | None = None
  """Simulated (= wall) seconds; None: until interrupted."""
  physics_dt: float = 0.002
  odom_hz: float = 100.0
  topics: WireTopics = field(default_factory=WireTopics)
  """The topics written (and rt/lowcmd read); ``cloud_type`` the clouds' message type."""
  cloud_frame_id: str = "mid360"
  mode_machine: int = G1_MODE_MACHINE
  lidar: bool = True
  start_xy: tuple[float, float] = (0.0, 0.0)
  start_yaw: float = 0.0
  seed: int = 0
  faults: tuple[tuple[str, float], ...] = ()
  """(fault, time s) pairs, fault one of :data:`omnistair.sim.bridge_faults.FAULTS`."""
  gantry_s: float = 3.0
  """The gantry is released this long after the first command with stiffness (the 2.5 s ramp and a
  moment in hold); 0: no gantry."""
  gantry: GantryCfg = field(default_factory=GantryCfg)
  status_path: str | None = None
  """A JSON file rewritten every second with the summary so far (read after a kill)."""
  switch_interval_s: float = 0.0005


def _rpy(q: np.ndarray) -> np.ndarray:
  w, x, y, z = q
  return np.array([math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
                   math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x)))),
                   math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))])


class Bridge:
  """The simulated G1 and its sensors on DDS (see the module docstring)."""

  def __init__(self, policy: str | Path | PolicyModel, terrain: TerrainSpec, dds: DdsCfg, cfg: BridgeCfg = BridgeCfg(),
               node: Node | None = None):
    from omnistair.sim.odometry import DriftingOdometry

    self.cfg, self.dds, self.terrain = cfg, dds, terrain
    policy_model = open_policy(policy)
    self.model = build_physics_model(policy_model.spec, terrain)
    self.model.opt.timestep = float(cfg.physics_dt)
    self.robot = PhysicsG1(self.model)
    names = self.robot.joint_names
    _, self.motor_of_joint = motor_map(names, "the physics model")  # [J] motor of MJCF joint j
    self.default_pose = PolicyRunner(policy_model, robot_joint_names=names).default_pose
    self.robot.place(terrain, cfg.start_xy, cfg.start_yaw, self.default_pose)  # as deploy sim
    m = self.model
    imu = m.site("imu_in_pelvis").id
    if not np.allclose(m.site_quat[imu], [1, 0, 0, 0]) or m.site_bodyid[imu] != m.body("pelvis").id:
      raise ValueError("the model's imu_in_pelvis site is not a pelvis frame: its orientation would differ")
    acc = int(m.sensor_adr[m.sensor("imu_lin_acc").id])
    self._acc = slice(acc, acc + 3)
    self.odometry = DriftingOdometry(rng=np.random.default_rng([cfg.seed, 1]))
    self.node = node if node is not None else Node(dds)
    self.w_state = self.node.writer(cfg.topics.lowstate, LowState_)
    self.r_cmd = self.node.reader(cfg.topics.lowcmd, LowCmd_, depth=16, wait=False)
    self.w_odom = self.node.writer(cfg.topics.odom, Odometry_)
    self.w_cloud = self.node.writer(cfg.topics.cloud, cfg.topics.cloud_idl, depth=CLOUD_WRITER_DEPTH)
    self._cloud_lock = threading.Lock()
    self.stats = {"steps": 0, "lowstate_published": 0, "lowstate_corrupted": 0, "lowcmd_received": 0,
                  "lowcmd_bad_crc": 0, "lowcmd_wrong_mode_machine": 0, "lowcmd_malformed": 0, "lowcmd_applied": 0,
                  "odometry_published": 0, "clouds_published": 0, "late_steps": 0, "publish_errors": 0}
    self.last_error: str | None = None
    self.base_z: list[float] = []
    self.lowcmd_gaps_ms: list[float] = []
    self.max_lag_ms = 0.0
    self.t = 0.0
    self.t0_wall: float | None = None
    self.nominal_base_z = float(self.robot.base_pose()[0][2])
    self.first_cmd_t: float | None = None
    self.first_stiff_t: float | None = None
    self.gantry = Gantry(self.robot, cfg.gantry, cfg.gantry_s)
    self.fell_at: float | None = None
    self.lidar_stats: dict | None = None
    """The lidar thread's counters (None without the lidar)."""
    self._last_cmd_wall: float | None = None

  def _error(self, message: str) -> None:
    self.last_error = message

  # ------------------------------------------------------------------ publishing
  def publish_cloud(self, stamp: float, pts: np.ndarray) -> None:
    if self.cfg.topics.cloud_type == "pointcloud2":
      data = encode_pointcloud2(stamp, pts, self.cfg.cloud_frame_id)
    else:
      from omnistair.io.livox import encode_cdr

      data = encode_cdr(stamp, self.cfg.cloud_frame_id, pts)
    with self._cloud_lock:
      write_raw(self.w_cloud, data)
      self.stats["clouds_published"] += 1

  def _lowstate(self, corrupt: bool) -> bytes:
    """The state after the last step: encoders and the IMU's orientation and gyro from qpos / qvel (the
    ``imu_in_pelvis`` site is not rotated on the pelvis: its frame is the pelvis'), the accelerometer and the
    torques as MuJoCo computed them during the step."""
    r = self.robot
    s = r.state()
    _, gyro = r.base_velocity()  # the free joint's angular velocity is in the body frame
    n = len(G1_JOINTS)
    q, dq, tau = np.zeros(n), np.zeros(n), np.zeros(n)
    q[self.motor_of_joint] = s.joint_pos
    dq[self.motor_of_joint] = s.joint_vel
    tau[self.motor_of_joint] = r.joint_torques()
    img = lowstate_image(int(round(self.t * 1000)), self.cfg.mode_machine, s.base_quat, gyro,
                         r.data.sensordata[self._acc], _rpy(s.base_quat), q, dq, tau_est=tau)
    if corrupt:
      img[-1] ^= 0xFF  # the CRC's last byte
    return LOWSTATE.serialize_c(img)

  def _apply_commands(self) -> None:
    newest = None
    for raw, _ in take_raw(self.r_cmd, 16):
      self.stats["lowcmd_received"] += 1
      try:
        f = decode_lowcmd(raw)
      except ValueError:
        self.stats["lowcmd_malformed"] += 1
        continue
      if not f.crc_ok:
        self.stats["lowcmd_bad_crc"] += 1
        continue
      if f.mode_machine != self.cfg.mode_machine:
        self.stats["lowcmd_wrong_mode_machine"] += 1
        continue
      newest = f
    if newest is None:
      return
    mo = self.motor_of_joint
    on = newest.mode[mo].astype(bool)  # a motor off gives no torque
    kp = np.where(on, newest.kp[mo], 0.0)
    kd = np.where(on, newest.kd[mo], 0.0)
    self.robot.apply(JointCommand(newest.q[mo].astype(np.float64), np.where(on, newest.dq[mo], 0.0),
                                  kp.astype(np.float64), kd.astype(np.float64),
                                  np.where(on, newest.tau[mo], 0.0).astype(np.float64)))
    now = time.perf_counter()
    if self._last_cmd_wall is not None:
      self.lowcmd_gaps_ms.append((now - self._last_cmd_wall) * 1e3)
    self._last_cmd_wall = now
    if self.first_cmd_t is None:
      self.first_cmd_t = self.t
    if self.first_stiff_t is None and float(np.max(kp)) > 0:
      self.first_stiff_t = self.t
    self.stats["lowcmd_applied"] += 1

  # ------------------------------------------------------------------ loop
  def run(self, stop: threading.Event | None = None) -> dict:
    stop = stop if stop is not None else threading.Event()
    c = self.cfg
    old_switch = sys.getswitchinterval()
    sys.setswitchinterval(c.switch_interval_s)
    lidar = LidarThread(self.model, c.seed, self.publish_cloud, self._error) if c.lidar else None
    if lidar is not None:
      lidar.warmup()
    self._lowstate(False)
    encode_odometry(0.0, np.zeros(3), np.array([1.0, 0, 0, 0]))
    dt = self.model.opt.timestep
    odom_every = max(1, int(round(1.0 / (c.odom_hz * dt))))
    cloud_every = max(1, int(round((lidar.frame_dt if lidar else 0.1) / dt)))
    faults = FaultSchedule(c.faults)
    self.t0_wall = time.time()
    pc0 = time.perf_counter()
    next_status = 1.0
    k = 0
    try:
      while not stop.is_set():
        if c.seconds is not None and self.t >= c.seconds:
          break
        faults.advance(self.t)
        lag = pc0 + self.t - time.perf_counter()
        if lag > 0:
          time.sleep(lag)
        elif -lag > dt:
          self.stats["late_steps"] += 1
          self.max_lag_ms = max(self.max_lag_ms, -lag * 1e3)
        self._apply_commands()
        self.gantry.update(self.t, self.first_stiff_t)
        self.robot.step(1, forward=False)  # the state read below is the new qpos / qvel
        k += 1
        self.t = k * dt
        stamp = self.t0_wall + self.t
        try:
          corrupt = faults.corrupt_state(self.t, k)
          write_raw(self.w_state, self._lowstate(corrupt), int(stamp * 1e9))
          self.stats["lowstate_published"] += 1
          self.stats["lowstate_corrupted"] += int(corrupt)
          if faults.odometry_on and k % odom_every == 0:
            pos, quat = self.robot.base_pose()
            ep, eq = self.odometry.update(self.t, pos, quat)
            write_raw(self.w_odom, encode_odometry(stamp, ep, eq), int(stamp * 1e9))
            self.stats["odometry_published"] += 1
          if lidar is not None and k % cloud_every == 0:
            if lidar.submit(self.t, stamp, self.robot.data, faults.next_cloud()):
              faults.cloud_taken()
        except Exception as e:  # a DDS write error is counted; the physics goes on
          self.stats["publish_errors"] += 1
          self.last_error = f"{type(e).__name__}: {e}"
        self.stats["steps"] = k
        if k % max(1, int(round(0.02 / dt))) == 0:
          z = float(self.robot.base_pose()[0][2])
          self.base_z.append(z)
          if self.fell_at is None and z < self.nominal_base_z - 0.3:
            self.fell_at = self.t
        if c.status_path is not None and self.t >= next_status:
          next_status += 1.0
          self._write_status(lidar)
    except KeyboardInterrupt:
      self.last_error = "interrupted"
    finally:
      if lidar is not None:
        lidar.stop()
      sys.setswitchinterval(old_switch)
    self.lidar_stats = None if lidar is None else dict(lidar.stats)
    res = self.summary()
    if c.status_path is not None:
      self._write_status(None, res)
    return res

  def _write_status(self, lidar, res: dict | None = None) -> None:
    from omnistair import strict_json

    if res is None:
      self.lidar_stats = None if lidar is None else dict(lidar.stats)
      res = self.summary()
    p = Path(self.cfg.status_path)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(strict_json.dumps(res))
    os.replace(tmp, p)

  def summary(self) -> dict:
    z = np.asarray(self.base_z)
    pos, _ = self.robot.base_pose()
    return {
      "terrain": self.terrain.name, "physics_dt": float(self.model.opt.timestep), "simulated_s": self.t,
      "dds": {"domain_id": self.dds.domain_id, "interface": self.dds.interface, **self.cfg.topics.summary()},
      "mode_machine": self.cfg.mode_machine, **self.stats,
      "lidar": self.lidar_stats, "max_lag_ms": self.max_lag_ms,
      "first_command_s": self.first_cmd_t, "gantry_released_s": self.gantry.released_at,
      "lowcmd_gap_ms": None if not self.lowcmd_gaps_ms else percentiles(self.lowcmd_gaps_ms, ("p50", "p99", "max")),
      "base_height": {"nominal": self.nominal_base_z, "final": float(pos[2]),
                      "min": None if z.size == 0 else float(z.min()), "max": None if z.size == 0 else float(z.max())},
      "base_xy": [float(pos[0]), float(pos[1])], "fell_at": self.fell_at, "error": self.last_error,
    }
