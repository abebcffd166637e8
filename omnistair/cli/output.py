"""What a command prints: one strict JSON document on stdout, everything else on stderr.

Every ``--json`` of the ``omnistair`` commands goes through :func:`print_json` (RFC 8259: NaN and
infinities become null, see omnistair.strict_json); the work of a command that prints banners or
tables of its own (mjlab's managers, Warp's module loads, rsl_rl's networks) runs inside
:func:`stdout_to_stderr`.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
from typing import Any, Callable, Iterator

from omnistair.strict_json import dumps, json_safe

__all__ = ["dumps", "finish_run", "json_safe", "print_json", "print_stage_table", "print_transitions", "quiet",
           "stdout_to_stderr", "two_decimals"]


def print_json(doc: Any, indent: int | None = None) -> None:
  """Print ``doc`` as the one JSON document of a command's stdout."""
  sys.stdout.write(dumps(doc, indent) + "\n")
  sys.stdout.flush()


def finish_run(res: dict, json_out: bool, print_table: Callable[[dict], None],
               interrupted: bool | None = None) -> int:
  """The end of a command that runs until a time, SIGTERM or Ctrl-C (``deploy run``, ``deploy bridge``, ``map
  serve``, ``play``): its summary as the JSON document or as a table, and the exit code, 130 when it was
  interrupted (``interrupted``, or by default the summary's ``error`` being ``"interrupted"``), else 0."""
  if json_out:
    print_json(res)
  else:
    print_table(res)
  if interrupted is None:
    interrupted = res.get("error") == "interrupted"
  return 130 if interrupted else 0


def two_decimals(value: float | None) -> str:
  """A number of a table with two decimals, ``-`` for a missing one (a latency never measured)."""
  return "-" if value is None else f"{value:.2f}"


def _flush_c_stdio() -> None:
  try:
    import ctypes

    ctypes.CDLL(None).fflush(None)
  except (OSError, AttributeError):
    pass


@contextlib.contextmanager
def stdout_to_stderr() -> Iterator[None]:
  """Inside the block, Python prints and C-level writes to file descriptor 1 go to stderr."""
  original = sys.stdout
  original.flush()
  saved = None
  try:
    saved = os.dup(1)
    os.dup2(2, 1)
  except OSError:  # no usable descriptor 1 (closed stdout): redirect Python's writes only
    saved = None
  try:
    with contextlib.redirect_stdout(sys.stderr):
      yield
  finally:
    original.flush()  # what was written through a reference to it taken before the block
    sys.stderr.flush()
    if saved is not None:
      _flush_c_stdio()
      os.dup2(saved, 1)
      os.close(saved)


@contextlib.contextmanager
def quiet(verbose: bool = False) -> Iterator[None]:
  """Inside the block, what is printed (Python and C level, stdout and stderr: the libraries' banners,
  tables and warnings) goes to a temporary log, dropped at the end; an exception other than a
  :class:`omnistair.errors.UserError` (an internal failure) prints the log on stderr first, as the
  traceback's context. ``verbose``: nothing is hidden, stdout goes to stderr (:func:`stdout_to_stderr`).
  """
  if verbose:
    with stdout_to_stderr():
      yield
    return
  from omnistair.errors import UserError

  sys.stdout.flush()
  sys.stderr.flush()
  log = tempfile.TemporaryFile("w+", encoding="utf-8", errors="replace")
  saved: list[tuple[int, int]] = []
  for fd in (1, 2):
    try:
      saved.append((fd, os.dup(fd)))
      os.dup2(log.fileno(), fd)
    except OSError:  # no usable descriptor (closed stdout): Python's writes are redirected still
      pass
  failed = False
  try:
    with contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
      yield
  except UserError:
    raise
  except Exception:
    failed = True
    raise
  finally:
    log.flush()
    _flush_c_stdio()
    for fd, copy in saved:
      os.dup2(copy, fd)
      os.close(copy)
    if failed:
      log.seek(0)
      sys.stderr.write(log.read())
      sys.stderr.flush()
    log.close()


def print_stage_table(stage_ms: dict) -> None:
  """The controller's stage times (``stage_ms`` of a deploy JSON: p50 / p99 / max per stage) as a table."""
  print(f"{'stage (ms)':<12}{'p50':>8}{'p99':>8}{'max':>8}")
  for k in ("extraction", "egau", "policy", "tick"):
    st = stage_ms[k]
    print(f"{k:<12}{two_decimals(st['p50']):>8}{two_decimals(st['p99']):>8}{two_decimals(st['max']):>8}")


def print_transitions(transitions: list[dict]) -> None:
  """The supervisor's mode transitions of a deploy JSON, one line each."""
  print("transitions:")
  for tr in transitions:
    print(f"  {tr['t']:7.2f} s  {tr['from']} -> {tr['to']}: {tr['cause']}")
