"""The 500 Hz ``rt/lowcmd`` writer: a thread that sends the latest joint command every 2 ms.

The controller computes a command every 50 Hz tick; the robot's motor drivers want one every 2 ms,
and a PD target held only as long as each 50 Hz message lasts destabilises a G1 (real or simulated).
:class:`CommandWriter` holds the latest target (:meth:`~CommandWriter.set`) and writes it at
``rate_hz`` with the newest ``mode_machine`` of the robot's state and its CRC. It writes nothing
until it has both a command and a ``mode_machine``; ``set(None)`` stops the writes (the robot then
keeps its last command: the caller sends damping before that).

Timing: an absolute schedule (``next += period``) slept with ``time.sleep`` (the GIL released); a
period is the time between two writes, kept in a ring buffer for :meth:`~CommandWriter.stats`
(p50 / p99 / max, the jitter of the writer). A wake-up more than one period late resynchronises
the schedule (``overruns``) instead of bursting.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from omnistair.dds.background import BackgroundLoop
from omnistair.dds.transport import write_raw
from omnistair.dds.unitree_hg import LOWCMD, NUM_MOTORS, lowcmd_image
from omnistair.deploy.messages import JointCommand
from omnistair.deploy.report import percentiles


def period_stats(periods_s: np.ndarray) -> dict:
  """n, p50 / p99 / max / mean (ms) of write periods (s)."""
  return percentiles(periods_s, ("n", "p50", "p99", "max", "mean"), scale=1e3, suffix="_ms")


class CommandWriter(BackgroundLoop):
  """Writes the latest :class:`JointCommand` (robot joint order) to ``rt/lowcmd`` at ``rate_hz``."""

  thread_name = "lowcmd-writer"

  def __init__(self, writer, motor_index: np.ndarray, rate_hz: float = 500.0, keep: int = 1 << 19,
               send=None):
    """``motor_index[j]``: the motor of robot joint j; ``send(bytes)`` overrides the DDS write (tests)."""
    super().__init__()
    self.writer = writer
    self.motor_index = np.asarray(motor_index, np.intp)
    if self.motor_index.size and (self.motor_index.max() >= NUM_MOTORS or self.motor_index.min() < 0):
      raise ValueError(f"motor indices must be in 0..{NUM_MOTORS - 1}")
    self.period = 1.0 / float(rate_hz)
    self._send = send if send is not None else (lambda data: write_raw(self.writer, data))
    self._lock = threading.Lock()
    self._cmd: JointCommand | None = None
    self._mode_machine: int | None = None
    self._sample: bytes | None = None
    self._periods = np.zeros(int(keep))
    self._n = 0
    self.writes = 0
    self.overruns = 0
    self.errors = 0
    self.last_error: str | None = None
    self.last_write: float | None = None

  # ---------------------------------------------------------------- inputs
  def set(self, cmd: JointCommand | None) -> None:
    """The command to send from now on (None: stop sending)."""
    with self._lock:
      self._cmd = cmd
      self._sample = None

  def set_mode_machine(self, mode_machine: int) -> None:
    with self._lock:
      if mode_machine != self._mode_machine:
        self._mode_machine = int(mode_machine)
        self._sample = None

  def encode(self, cmd: JointCommand, mode_machine: int) -> bytes:
    """The serialized LowCmd_ of a command: joints scattered to their motors, other motors off."""
    def motors(v):
      out = np.zeros(NUM_MOTORS)
      out[self.motor_index] = np.asarray(v, np.float64)
      return out

    mode = np.zeros(NUM_MOTORS, np.uint8)
    mode[self.motor_index] = 1
    img = lowcmd_image(motors(cmd.q), motors(cmd.dq), motors(cmd.kp), motors(cmd.kd), motors(cmd.tau_ff),
                       mode_machine, mode=mode)
    return LOWCMD.serialize_c(img)

  def _current(self) -> bytes | None:
    with self._lock:
      if self._sample is None and self._cmd is not None and self._mode_machine is not None:
        self._sample = self.encode(self._cmd, self._mode_machine)
      return self._sample

  # ---------------------------------------------------------------- thread
  def _run(self) -> None:
    nxt = time.perf_counter()
    last = None
    while not self._stop.is_set():
      nxt += self.period
      lag = nxt - time.perf_counter()
      if lag > 0:
        time.sleep(lag)
      now = time.perf_counter()
      if now - nxt > self.period:  # a period or more late: resynchronise
        self.overruns += 1
        nxt = now
      data = self._current()
      if data is None:
        last = None
        continue
      try:
        self._send(data)
      except Exception as e:  # counted, never fatal: the next period tries again
        self.errors += 1
        self.last_error = f"{type(e).__name__}: {e}"
        continue
      self.writes += 1
      self.last_write = now
      if last is not None:
        self._periods[self._n % self._periods.size] = now - last
        self._n += 1
      last = now

  def periods(self) -> np.ndarray:
    """Write periods (s) kept (the last ``keep``), oldest first."""
    n, k = self._n, self._periods.size
    return self._periods[:n].copy() if n <= k else np.roll(self._periods, -(n % k)).copy()

  def stats(self) -> dict:
    return {"rate_hz": 1.0 / self.period, "writes": self.writes, "overruns": self.overruns, "errors": self.errors,
            "period": period_stats(self.periods())}
