"""The wall-clock pacing of the loops on the wire (``deploy run``'s controller, ``map serve``'s 50 Hz node)."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator


def paced_ticks(dt: float, stop: threading.Event, seconds: float | None, t0: float) -> Iterator[float]:
  """A tick every ``dt`` s of the wall clock until ``stop`` is set or ``seconds`` have passed since ``t0``
  (``time.time()``); yields how late (ms) each tick starts. A tick a whole period late skips the ticks it missed
  instead of catching up with a burst."""
  wall0 = time.perf_counter()
  k = 0
  while not stop.is_set():
    k += 1
    target = wall0 + k * dt
    lag = target - time.perf_counter()
    if lag > 0:
      time.sleep(lag)
    late_ms = max(0.0, (time.perf_counter() - target) * 1e3)
    if seconds is not None and time.time() - t0 >= seconds:
      return
    yield late_ms
    if late_ms > dt * 1e3:
      wall0 += (late_ms // (dt * 1e3)) * dt
