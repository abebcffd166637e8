"""The onboard controller on the wire: :class:`omnistair.deploy.controller.Controller` fed over DDS.

The same controller as ``deploy sim`` (policy, rolling map + EGAU, supervisor), with the robot and the
ROS 2 nodes on DDS instead of the simulation:

* a receive thread (:class:`Inbox`) waits on the readers (the GIL released while it waits) and decodes
  what arrives with numpy: ``rt/lowstate`` (CRC checked, bad ones dropped and counted; its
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
command (:func:`check_no_other_commander`) and sends the robot to damping if it appears later.
"""

from __future__ import annotations

import collections
import math
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from omnistair.dds.command_writer import CommandWriter
from omnistair.dds.remote import RemoteKeys, decode_remote
from omnistair.dds.ros2_msgs import CloudTooLarge, Odometry_, decode_custommsg, decode_odometry, decode_pointcloud2
from omnistair.dds.background import BackgroundLoop
from omnistair.dds.transport import DdsCfg, Node, matched_writers, take_raw
from omnistair.dds.unitree_hg import LowCmd_, LowState_, decode_lowstate
from omnistair.dds.wire_topics import WireTopics
from omnistair.deploy.commands import CommandSegment, LatestCommand, ScriptedCommand
from omnistair.deploy.controller import Controller, TickRecord
from omnistair.deploy.messages import Cloud, JointCommand, OdometrySample, RobotState
from omnistair.deploy.motors import motor_map
from omnistair.deploy.odometry import OdometryBuffer
from omnistair.deploy.perception import OnboardPerception
from omnistair.deploy.policy import PolicyModel, PolicyRunner, open_policy
from omnistair.deploy.report import perception_json, percentiles, transitions_json
from omnistair.deploy.supervisor import WALKING, SupervisorCfg
from omnistair.errors import UserError
from omnistair.io.topics import LOWCMD_TOPIC

class AnotherCommander(UserError):
  """Another process publishes ``rt/lowcmd``: two commanders would fight over the motors."""


@dataclass(frozen=True)
class OnboardCfg:
  seconds: float | None = None
  """Run time (s) from the start of the loop; None: until interrupted."""
  stand_at: float | None = None
  """Stand request this many seconds after the first robot state (None: the remote's start key)."""
  walk_at: float | None = None
  """Walk request this many seconds after the first robot state, retried each tick (None: the remote's A key)."""
  command: str = "script"
  """Velocity command: 'script' (``velocity``) or 'remote' (the remote's sticks scaled to the trained ranges)."""
  velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
  max_cloud_points: int = 200_000
  """Clouds with more points are refused and counted (the Mid-360 gives ~20k per 10 Hz frame)."""
  writer_hz: float = 500.0
  discovery_s: float = 1.0
  """How long to listen for another rt/lowcmd publisher before the first command."""
  damping_s: float = 0.5
  """Damping sent for this long at the end, before the writer stops."""
  supervisor: SupervisorCfg = field(default_factory=SupervisorCfg)
  switch_interval_s: float = 0.0005
  """Python's thread switch interval while running (the 500 Hz writer must get the GIL in time)."""


class Inbox(BackgroundLoop):
  """The receive thread: decodes what the readers get and keeps it for the control loop."""

  thread_name = "dds-inbox"

  def __init__(self, node: Node, topics: WireTopics, writer: CommandWriter | None, max_cloud_points: int):
    super().__init__()
    self.node = node
    self.writer = writer
    self.max_cloud_points = int(max_cloud_points)
    self.cloud_type = topics.cloud_type
    self.r_state = node.reader(topics.lowstate, LowState_, depth=8)
    self.r_odom = node.reader(topics.odom, Odometry_, depth=64)
    self.r_cloud = node.reader(topics.cloud, topics.cloud_idl, depth=2, reliable=topics.cloud_reliable)
    self._lock = threading.Lock()
    self.state: tuple[float, object] | None = None  # (receive time, LowStateFrame)
    self.odometry: collections.deque = collections.deque(maxlen=256)
    self.clouds: collections.deque = collections.deque(maxlen=2)
    self.cloud_sources: collections.OrderedDict = collections.OrderedDict()  # stamp -> publication time (s)
    self.keys = RemoteKeys()
    self.key_edges: set[str] = set()
    self.sticks = (0.0, 0.0, 0.0, 0.0)
    self.stats = {"states": 0, "states_bad_crc": 0, "states_malformed": 0, "odometry": 0, "odometry_malformed": 0,
                  "clouds": 0, "clouds_oversize": 0, "clouds_malformed": 0, "clouds_empty": 0,
                  "cloud_points_nonfinite": 0, "clouds_backlog_dropped": 0, "errors": 0}
    self.last_error: str | None = None

  def _run(self) -> None:
    while not self._stop.is_set():
      self.node.wait(0.05)
      try:
        self.poll()
      except Exception as e:  # never lose the thread: counted, the loop's staleness checks take over
        self.stats["errors"] += 1
        self.last_error = f"{type(e).__name__}: {e}"

  def poll(self) -> None:
    """Take and decode everything pending (the thread's body; callable directly in tests)."""
    s = self.stats
    for raw, _ in take_raw(self.r_state, 8):
      now = time.time()
      try:
        f = decode_lowstate(raw)
      except ValueError:
        s["states_malformed"] += 1
        continue
      if not f.crc_ok:
        s["states_bad_crc"] += 1
        continue
      s["states"] += 1
      if self.writer is not None:
        self.writer.set_mode_machine(f.mode_machine)
      try:
        r = decode_remote(f.wireless_remote)
      except ValueError:
        r = None
      with self._lock:
        self.state = (now, f)
        if r is not None:
          self.key_edges |= self.keys.update(r)
          self.sticks = (r.lx, r.ly, r.rx, r.ry)
    for raw, _ in take_raw(self.r_odom, 64):
      try:
        o = decode_odometry(raw)
      except ValueError:
        s["odometry_malformed"] += 1
        continue
      s["odometry"] += 1
      self.odometry.append(OdometrySample(o.t, o.pos, o.quat))
    for raw, src_ns in take_raw(self.r_cloud, 2):
      s["clouds"] += 1
      try:
        c = (decode_pointcloud2 if self.cloud_type == "pointcloud2" else decode_custommsg)(raw, self.max_cloud_points)
      except CloudTooLarge:
        s["clouds_oversize"] += 1
        continue
      except (ValueError, UnicodeDecodeError):
        s["clouds_malformed"] += 1
        continue
      pts = c.points
      ok = np.isfinite(pts).all(axis=1)
      bad = int(pts.shape[0] - np.count_nonzero(ok))
      if bad:
        s["cloud_points_nonfinite"] += bad
        pts = pts[ok]
      if pts.shape[0] == 0:
        s["clouds_empty"] += 1
        continue
      with self._lock:
        if len(self.clouds) == self.clouds.maxlen:
          s["clouds_backlog_dropped"] += 1
        self.clouds.append((c.t, pts))
        self.cloud_sources[round(c.t, 6)] = src_ns * 1e-9
        while len(self.cloud_sources) > 64:
          self.cloud_sources.popitem(last=False)

  def drain(self):
    """(state, odometry samples, clouds, key edges, sticks) received since the last drain."""
    with self._lock:
      state = self.state
      odom = [self.odometry.popleft() for _ in range(len(self.odometry))]
      clouds = list(self.clouds)
      self.clouds.clear()
      edges, self.key_edges = self.key_edges, set()
      return state, odom, clouds, edges, self.sticks

  def published_at(self, stamp: float) -> float | None:
    with self._lock:
      return self.cloud_sources.get(round(stamp, 6))


def check_no_other_commander(node: Node, topic: str = LOWCMD_TOPIC, discovery_s: float = 1.0, reader=None):
  """Listen ``discovery_s`` on ``topic``; :class:`AnotherCommander` when another writer is there. Returns the
  reader (kept by the loop to watch for one appearing later)."""
  r = reader if reader is not None else node.reader(topic, LowCmd_, depth=1, wait=False)
  deadline = time.time() + discovery_s
  while True:
    n = matched_writers(r)
    if n:
      raise AnotherCommander(
        f"{n} other publisher(s) of {topic} on DDS domain {node.cfg.domain_id} ({node.cfg.interface}): stop the "
        "other controller (or the robot's built-in motion control) first")
    if time.time() >= deadline:
      return r
    time.sleep(0.02)


class OnboardLoop:
  """The controller, its DDS inbox and its 500 Hz writer: :meth:`run` until ``cfg.seconds``."""

  def __init__(self, policy: str | Path | PolicyModel, dds: DdsCfg, topics: WireTopics = WireTopics(),
               cfg: OnboardCfg = OnboardCfg(), maps: str = "egau", recon_model: str | None = None,
               extrinsic: tuple[np.ndarray, np.ndarray] | None = None, threads: int = 1, node: Node | None = None,
               monitor=None):
    from omnistair.perception.recon_onnx import SHIPPED_MODEL, ReconRunner

    if maps not in ("egau", "raw"):
      raise ValueError(f"maps must be 'egau' or 'raw' on the robot, got {maps!r}")
    self.cfg, self.topics, self.dds, self.maps_mode = cfg, topics, dds, maps
    policy_model = open_policy(policy, threads)
    # the robot's joints: the policy's in motor order
    self.robot_joints, self.motor_index = motor_map(policy_model.spec.joint_names, str(policy_model.path),
                                                    in_motor_order=True)
    self.policy = PolicyRunner(policy_model, robot_joint_names=self.robot_joints)
    self.node = node if node is not None else Node(dds)
    self._monitor = monitor if monitor is not None else self.node.reader(topics.lowcmd, LowCmd_, depth=1, wait=False)
    self.odometry = OdometryBuffer()
    recon = None
    if maps == "egau":
      recon = ReconRunner(recon_model if recon_model is not None else SHIPPED_MODEL, num_threads=threads)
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
    self.cloud_latency_ms: list[float] = []
    self.late_ms: list[float] = []
    self.other_commanders = 0
    self.modes_reached: list[str] = []
    self.state_loss: list[dict] = []
    self.t0: float | None = None
    self.first_state_t: float | None = None
    self._last_state_recv: float | None = None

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
    if c.stand_at is not None and since >= c.stand_at and not getattr(self, "_stood", False):
      self._stood = ctl.stand(now)
    if c.walk_at is not None and since >= c.walk_at and ctl.supervisor.mode not in WALKING \
        and not getattr(self, "_walked", False):
      self._walked = ctl.walk(now)

  def _record(self, now: float, rec: TickRecord, late_ms: float) -> None:
    sup = self.controller.supervisor
    if not self.modes_reached or self.modes_reached[-1] != rec.mode:
      if rec.mode not in self.modes_reached:
        self.modes_reached.append(rec.mode)
    pm = rec.policy_map
    snap = self.perception.map.snapshot
    if snap is not None and snap.t != getattr(self, "_last_snap_t", None):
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
    wall0 = time.perf_counter()
    k = 0
    self.error: str | None = None
    try:
      while not stop.is_set():
        k += 1
        target = wall0 + k * dt
        lag = target - time.perf_counter()
        if lag > 0:
          time.sleep(lag)
        late_ms = max(0.0, (time.perf_counter() - target) * 1e3)
        now = time.time()
        if self.cfg.seconds is not None and now - self.t0 >= self.cfg.seconds:
          break
        self._feed(now)
        self._operator(now)
        others = matched_writers(self._monitor) - 1  # ours is one
        if others > 0:
          self.other_commanders = max(self.other_commanders, others)
          ctl.supervisor.damp(now, f"another publisher of {self.topics.lowcmd} appeared")
        rec = ctl.tick(now)
        self.writer.set(rec.command)
        self._record(now, rec, late_ms)
        if late_ms > dt * 1e3:  # a whole tick late: do not try to catch up with a burst
          wall0 += (late_ms // (dt * 1e3)) * dt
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
    ctl = self.controller
    sup = ctl.supervisor
    recs = self.records
    walking = [r for r in recs if r["walking"]]
    t0 = self.t0 or 0.0
    return {
      "policy": str(self.policy.path), "maps": self.maps_mode,
      "dds": {"domain_id": self.dds.domain_id, "interface": self.dds.interface, **self.topics.summary()},
      "seconds": self.cfg.seconds, "ticks": len(recs), "policy_ticks": len(walking),
      "control_dt": self.policy.spec.control_dt,
      "first_state_s": None if self.first_state_t is None else self.first_state_t - t0,
      "modes_reached": list(self.modes_reached), "final_mode": sup.mode,
      "transitions": transitions_json(sup.transitions, t0),
      "faults": dict(sup.faults), "state_loss_to_damping": self.state_loss,
      "stage_ms": {"extraction": percentiles([r["extract_ms"] for r in recs
                                              if r["map_age"] is not None or r["extract_ms"]]),
                   "egau": percentiles([r["egau_ms"] for r in recs if r["egau_ms"]]),
                   "policy": percentiles([r["policy_ms"] for r in walking]),
                   "tick": percentiles([r["tick_ms"] for r in recs])},
      "deadline_misses": int(ctl.stats["deadline_misses"]), "late_ms": percentiles([r["late_ms"] for r in recs]),
      "cloud_to_tick_ms": percentiles(self.cloud_latency_ms),
      "command_writer": None if self.writer is None else self.writer.stats(),
      "received": None if self.inbox is None else dict(self.inbox.stats),
      "perception": perception_json(self.perception, getattr(self, "fusion_stats", None)),
      "odometry_buffer": dict(self.odometry.stats), "controller": dict(ctl.stats),
      "other_lowcmd_publishers": self.other_commanders, "error": getattr(self, "error", None),
    }

  def timeline(self) -> list[dict]:
    return self.records
