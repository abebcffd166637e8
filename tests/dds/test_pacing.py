"""The loops' wall-clock pacing: ticks a period apart, ended by the stop event or the time limit, and a tick a
whole period late skips what it missed instead of bursting."""

import threading
import time

from omnistair.dds.pacing import paced_ticks


def test_ends_at_the_time_limit_with_about_one_tick_a_period():
  t0 = time.time()
  n = sum(1 for _ in paced_ticks(0.01, threading.Event(), 0.2, t0))
  assert 5 <= n <= 20  # 19 at exactly 10 ms; a stalled machine gives fewer, never more


def test_stop_event_ends_it():
  stop = threading.Event()
  got = []
  for late in paced_ticks(0.005, stop, None, time.time()):
    got.append(late)
    if len(got) == 3:
      stop.set()
  assert len(got) == 3 and all(x >= 0 for x in got)


def test_a_late_tick_skips_instead_of_bursting():
  stop = threading.Event()
  starts = []
  for _ in paced_ticks(0.01, stop, None, time.time()):
    starts.append(time.perf_counter())
    if len(starts) == 1:
      time.sleep(0.055)  # five periods late
    if len(starts) == 4:
      stop.set()
  # tick 2 starts at once (late); tick 3 waits for its slot on the period grid and tick 4 comes a period after
  # it. Catching up would run ticks 3 and 4 back to back with tick 2.
  assert starts[3] - starts[2] > 0.005
