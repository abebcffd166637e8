"""A daemon thread that runs ``_run`` until ``stop()``: the 500 Hz command writer and the DDS inbox."""

from __future__ import annotations

import threading


class BackgroundLoop:
  """``start()`` runs ``self._run`` on a daemon thread named ``thread_name``; ``stop()`` sets
  ``self._stop`` (which ``_run`` polls) and joins the thread for up to 2 s."""

  thread_name = "omnistair-loop"

  def __init__(self) -> None:
    self._stop = threading.Event()
    self._thread: threading.Thread | None = None

  def _run(self) -> None:
    raise NotImplementedError

  def start(self):
    self._thread = threading.Thread(target=self._run, name=self.thread_name, daemon=True)
    self._thread.start()
    return self

  def stop(self) -> None:
    self._stop.set()
    if self._thread is not None:
      self._thread.join(timeout=2.0)
      self._thread = None
