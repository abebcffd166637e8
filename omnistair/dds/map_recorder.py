"""What ``map serve --record DIR`` writes: the samples it publishes, as a ROS 2 bag, on a thread of its own.

The 50 Hz loop hands each serialized sample over (:meth:`BagRecorder.put`, never blocking: a full queue drops
the sample and counts it); the thread writes them with :class:`omnistair.io.ros2.BagWriter` at their publication
time (a bag's receive time), and :meth:`BagRecorder.close` writes what is left before closing the bag.
"""

from __future__ import annotations

import queue
import threading
from pathlib import Path


class BagRecorder:
  """A ROS 2 bag of raw samples, written on a background thread (``topics``: ROS 2 topic -> message type). The
  thread opens, writes and closes the bag (sqlite3 objects belong to the thread that made them); an error
  opening it is raised here."""

  def __init__(self, path: str | Path, topics: dict[str, str], storage: str = "sqlite3", depth: int = 512):
    self.path = Path(path)
    self._q: queue.Queue = queue.Queue(maxsize=depth)
    self._done = threading.Event()
    self._opened = threading.Event()
    self._open_error: BaseException | None = None
    self.stats = {"messages": 0, "dropped": 0, "errors": 0}
    self.per_topic = {t: 0 for t in topics}
    self.last_error: str | None = None
    self._thread = threading.Thread(target=self._run, args=(topics, storage), name="map-record", daemon=True)
    self._thread.start()
    self._opened.wait()
    if self._open_error is not None:
      self._thread.join()
      raise self._open_error

  def put(self, topic: str, raw: bytes, t: float) -> None:
    """Queue one sample of ``topic`` received (published) at ``t`` s; dropped and counted when the queue is full."""
    try:
      self._q.put_nowait((topic, raw, t))
    except queue.Full:
      self.stats["dropped"] += 1

  def _run(self, topics: dict[str, str], storage: str) -> None:
    from omnistair.io.ros2 import BagWriter

    try:
      writer = BagWriter(self.path, topics, storage)
    except BaseException as e:  # raised by __init__
      self._open_error = e
      self._opened.set()
      return
    self._opened.set()
    try:
      while not (self._done.is_set() and self._q.empty()):
        try:
          topic, raw, t = self._q.get(timeout=0.1)
        except queue.Empty:
          continue
        try:
          writer.write(topic, raw, t)
          self.stats["messages"] += 1
          self.per_topic[topic] += 1
        except Exception as e:  # a write error is counted; the server goes on
          self.stats["errors"] += 1
          self.last_error = f"{type(e).__name__}: {e}"
    finally:
      writer.close()

  def close(self) -> dict:
    """Write what is queued, close the bag; the counts (and the bag's path and topics)."""
    self._done.set()
    self._thread.join()
    return {"path": str(self.path), **self.stats, "topics": dict(self.per_topic), "last_error": self.last_error}
