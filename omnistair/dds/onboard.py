"""The onboard controller on the wire: :class:`omnistair.deploy.controller.Controller` fed over DDS.

The same controller as ``deploy sim`` (policy, rolling map + EGAU, supervisor), with the robot and the
ROS 2 nodes on DDS instead of the simulation:

* a receive thread (:class:`omnistair.dds.inbox.Inbox`) waits on the readers (the GIL released while it
  waits) and decodes what arrives with numpy: ``rt/lowstate`` (CRC checked, bad ones dropped and counted; its
  ``mode_machine`` goes to the command writer), the odometry, the clouds (oversized ones refused before
  their points are read, non-finite points dropped, both counted), the remote's keys and sticks;
* the control loop (:meth:`OnboardLoop.run`, the calling thread) ticks every ``control_dt`` on the wall
  clock: it hands what arrived to the controller (all controller calls on this one thread), runs the
  operator's requests, the tick, and gives the command to
* the 500 Hz writer (:class:`omnistair.dds.command_writer.CommandWriter`), which holds it between ticks.

Times are the wall clock (``time.time()``, the clock of the ROS 2 headers when the nodes run on the
same computer): a robot state is stamped when it is received, odometry and clouds carry their header
stamps. Operator: ``stand`` (ramp to the default pose) and ``walk`` come from ``stand_at`` / ``walk_at``
(seconds after the first robot state) or the remote (``start``: stand, ``A``: walk, ``B`` or ``select``:
damping at any time); at the end of the run, on Ctrl-C or on an error, damping is sent for
``damping_s`` before the writer stops. A second ``rt/lowcmd`` publisher is refused before the first
command (:func:`omnistair.dds.commander_check.check_no_other_commander`) and sends the robot to damping if
it appears later. The configuration is :class:`omnistair.dds.onboard_cfg.OnboardCfg`, the summary
:func:`omnistair.dds.onboard_summary.onboard_summary`.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from pathlib import Path

import numpy as np

from omnistair.dds.command_writer import CommandWriter
from omnistair.dds.commander_check import check_no_other_commander
from omnistair.dds.inbox import Inbox
from omnistair.dds.onboard_cfg import OnboardCfg
from omnistair.dds.onboard_summary import onboard_summary
from omnistair.dds.pacing import paced_ticks
from omnistair.dds.transport import DdsCfg, Node, matched_writers
from omnistair.dds.unitree_hg import LowCmd_
from omnistair.dds.wire_topics import WireTopics
from omnistair.deploy.commands import CommandSegment, LatestCommand, ScriptedCommand
from omnistair.deploy.controller import Controller, TickRecord
from omnistair.deploy.messages import Cloud, JointCommand, RobotState
from omnistair.deploy.motors import motor_map
from omnistair.deploy.odometry import OdometryBuffer
from omnistair.deploy.perception import OnboardPerception
from omnistair.deploy.policy import PolicyModel, PolicyRunner, open_policy
from omnistair.deploy.supervisor import WALKING


class OnboardLoop:
  """The controller, its DDS inbox and its 500 Hz writer: :meth:`run` until ``cfg.seconds``."""

  def __init__(self, policy: str | Path | PolicyModel, dds: DdsCfg, topics: WireTopics = WireTopics(),
               cfg: OnboardCfg = OnboardCfg(), maps: str = "egau", recon_model: str | None = None,
               extrinsic: tuple[np.ndarray, np.ndarray] | None = None, threads: int = 1, node: Node | None = None,
               monitor=None, providers: tuple[str, ...] | None = None):
    from omnistair.perception.recon_onnx import SHIPPED_MODEL, ReconRunner

    if maps not in ("egau", "raw"):
      raise ValueError(f"maps must be 'egau' or 'raw' on the robot, got {maps!r}")
    self.cfg, self.topics, self.dds, self.maps_mode = cfg, topics, dds, maps
    policy_model = open_policy(policy, threads, providers)
    # the robot's joints: the policy's in motor order
    self.robot_joints, self.motor_index = motor_map(policy_model.spec.joint_names, str(policy_model.path),
                                                    in_motor_order=True)
    self.policy = PolicyRunner(policy_model, robot_joint_names=self.robot_joints)
    self.node = node if node is not None else Node(dds)
    self._monitor = monitor if monitor is not None else self.node.reader(topics.lowcmd, LowCmd_, depth=1, wait=False)
    self.odometry = OdometryBuffer()
    recon = None
    if maps == "egau":
      recon = ReconRunner(recon_model if recon_model is not None else SHIPPED_MODEL, num_threads=threads,
                          providers=providers)
    self.perception = OnboardPerception(self.odometry, recon, asynchronous=True)
    if extrinsic is None:
      from omnistair.io.extrinsic import g1_mid360

      extrinsic = g1_mid360().as_tuple()
    self.sensor_pos_b = np.asarray(extrinsic[0], np.float64)
    self.sensor_mat_b = np.asarray(extrinsic[1], np.float64)
    ranges = self.policy.spec.command.get("ranges")
    self.ranges = ranges
    if cfg.command == "remote":
      self.command = LatestCommand(timeout_s=0.5, ranges=ranges)
    else:
      self.command = ScriptedCommand((CommandSegment(math.inf, *cfg.velocity),), start=0.0, ranges=ranges)
    self.controller = Controller(self.policy, self.perception, self.command, cfg.supervisor, odometry=self.odometry)
    self.writer: CommandWriter | None = None
    self.inbox: Inbox | None = None
    self.records: list[dict] = []
    """One dict per tick (the timeline's rows)."""
    self.cloud_latency_ms: list[float] = []
    """Per fused cloud: its publication to the first tick whose map holds it (ms)."""
    self.other_commanders = 0
    self.modes_reached: list[str] = []
    self.state_loss: list[dict] = []
    self.t0: float | None = None
    self.first_state_t: float | None = None
    self.error: str | None = None
    self.fusion_stats: dict | None = None
    """The fusion thread's counters, kept when it stops."""
    self._last_state_recv: float | None = None
    self._last_snap_t: float | None = None
    self._stood = False
    self._walked = False

  # ------------------------------------------------------------------ start-up
  def _sticks_to_command(self, t: float, sticks) -> None:
    lx, ly, rx, _ry = sticks
    r = self.ranges or {}

    def scale(v, axis):
      lo, hi = r.get(axis, (-1.0, 1.0))
      return v * (hi if v >= 0 else -lo)

    self.command.set(t, scale(ly, "lin_vel_x"), scale(-lx, "lin_vel_y"), scale(-rx, "ang_vel_z"))

  # ------------------------------------------------------------------ the loop
  def _feed(self, now: float) -> None:
    state, odom, clouds, edges, sticks = self.inbox.drain()
    ctl = self.controller
    if state is not None and state[0] != self._last_state_recv:
      recv, f = state
      self._last_state_recv = recv
      mi = self.motor_index
      ctl.on_state(RobotState(recv, f.q[mi].astype(np.float64), f.dq[mi].astype(np.float64),
                              f.quaternion.astype(np.float64), f.gyroscope.astype(np.float64)))
      if self.first_state_t is None:
        self.first_state_t = recv
    for o in odom:
      ctl.on_odometry(o)
    for t, pts in clouds:
      ctl.on_cloud(Cloud(t, pts, self.sensor_pos_b, self.sensor_mat_b))
    if self.cfg.command == "remote" and state is not None:
      self._sticks_to_command(now, sticks)
    if edges & {"B", "select"}:
      ctl.supervisor.damp(now, f"remote: {'B' if 'B' in edges else 'select'} pressed")
    elif "start" in edges:
      ctl.stand(now)
    elif "A" in edges:
      ctl.walk(now)

  def _operator(self, now: float) -> None:
    ctl, c = self.controller, self.cfg
    if self.first_state_t is None:
      return
    since = now - self.first_state_t
    if c.stand_at is not None and since >= c.stand_at and not self._stood:
      self._stood = ctl.stand(now)
    if c.walk_at is not None and since >= c.walk_at and ctl.supervisor.mode not in WALKING and not self._walked:
      self._walked = ctl.walk(now)

  def _record(self, now: float, rec: TickRecord, late_ms: float) -> None:
    sup = self.controller.supervisor
    if not self.modes_reached or self.modes_reached[-1] != rec.mode:
      if rec.mode not in self.modes_reached:
        self.modes_reached.append(rec.mode)
    pm = rec.policy_map
    snap = self.perception.map.snapshot
    if snap is not None and snap.t != self._last_snap_t:
      self._last_snap_t = snap.t
      pub = self.inbox.published_at(snap.t)
      if pub is not None:
        self.cloud_latency_ms.append((now - pub) * 1e3)
    st = self.controller.state
    odom_t = self.odometry.newest_t
    self.records.append({"t": now - self.t0, "mode": rec.mode, "cmd": rec.velocity_command.tolist(),
                         "state_age": None if st is None else now - st.t,
                         "odom_age": None if odom_t is None else now - odom_t,
                         "map_age": None if pm is None else pm.age, "tick_ms": rec.total_ms,
                         "extract_ms": rec.extract_ms, "egau_ms": rec.recon_ms, "policy_ms": rec.policy_ms,
                         "late_ms": late_ms, "walking": rec.mode in WALKING})
    if sup.transitions and sup.transitions[-1].t == now and "state_stale" in sup.transitions[-1].cause \
        and self._last_state_recv is not None:
      self.state_loss.append({"t": now - self.t0, "ms_since_last_state": (now - self._last_state_recv) * 1e3,
                              "tick_late_ms": late_ms})

  def run(self, stop: threading.Event | None = None) -> dict:
    """Run the loop; returns the summary (:meth:`summary`). :class:`AnotherCommander` when another rt/lowcmd
    publisher is matched before the first command."""
    stop = stop if stop is not None else threading.Event()
    check_no_other_commander(self.node, self.topics.lowcmd, 0.0, self._monitor)  # none appeared while loading
    old_switch = sys.getswitchinterval()
    sys.setswitchinterval(self.cfg.switch_interval_s)
    self.writer = CommandWriter(self.node.writer(self.topics.lowcmd, LowCmd_), self.motor_index,
                                self.cfg.writer_hz)
    self.writer.encode(JointCommand.damping(len(self.robot_joints), 1.0), 0)  # first encodings are slow
    self.writer.start()
    self.inbox = Inbox(self.node, self.topics, self.writer, self.cfg.max_cloud_points).start()
    dt = self.policy.spec.control_dt
    ctl = self.controller
    self.t0 = time.time()
    try:
      for late_ms in paced_ticks(dt, stop, self.cfg.seconds, self.t0):
        now = time.time()
        self._feed(now)
        self._operator(now)
        others = matched_writers(self._monitor) - 1  # ours is one
        if others > 0:
          self.other_commanders = max(self.other_commanders, others)
          ctl.supervisor.damp(now, f"another publisher of {self.topics.lowcmd} appeared")
        rec = ctl.tick(now)
        self.writer.set(rec.command)
        self._record(now, rec, late_ms)
    except KeyboardInterrupt:
      self.error = "interrupted"
    finally:
      self._shutdown()
      sys.setswitchinterval(old_switch)
    return self.summary()

  def _shutdown(self) -> None:
    now = time.time()
    ctl = self.controller
    ctl.supervisor.damp(now, "run ended: damping")
    n = len(self.robot_joints)
    if self.writer is not None:
      if ctl.supervisor.mode != "wait":
        self.writer.set(JointCommand.damping(n, ctl.supervisor.cfg.damping_kd))
        time.sleep(self.cfg.damping_s)
      self.writer.set(None)
      self.writer.stop()
    if self.inbox is not None:
      self.inbox.stop()
    if self.perception.fusion is not None:
      self.fusion_stats = dict(self.perception.fusion.stats)
    self.perception.close()

  # ------------------------------------------------------------------ results
  def summary(self) -> dict:
    """The JSON of the run (:func:`omnistair.dds.onboard_summary.onboard_summary`)."""
    return onboard_summary(self)

  def timeline(self) -> list[dict]:
    return self.records
