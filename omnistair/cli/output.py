"""What a command prints: one strict JSON document on stdout, everything else on stderr.

Every ``--json`` of the ``omnistair`` commands goes through :func:`print_json` (RFC 8259: NaN and
infinities become null); the work of a command that prints banners or tables of its own (mjlab's
managers, Warp's module loads, rsl_rl's networks) runs inside :func:`stdout_to_stderr`.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import sys
from pathlib import PurePath
from typing import Any, Iterator


def json_safe(obj: Any) -> Any:
  """``obj`` as plain JSON data: NaN and +-inf as None, numpy / torch scalars and arrays as numbers
  and lists, tuples as lists, paths as strings. Anything else that json cannot encode raises TypeError."""
  if obj is None or isinstance(obj, (bool, str, int)):
    return obj
  if isinstance(obj, float):
    return obj if math.isfinite(obj) else None
  if isinstance(obj, dict):
    return {str(k) if not isinstance(k, str) else k: json_safe(v) for k, v in obj.items()}
  if isinstance(obj, (list, tuple)):
    return [json_safe(v) for v in obj]
  if isinstance(obj, PurePath):
    return str(obj)
  if hasattr(obj, "tolist"):  # numpy arrays and scalars, torch tensors
    return json_safe(obj.tolist())
  raise TypeError(f"{type(obj).__name__} is not JSON data: {obj!r}"[:200])


def dumps(doc: Any, indent: int | None = None) -> str:
  """One strict JSON document (no NaN / Infinity: see :func:`json_safe`)."""
  return json.dumps(json_safe(doc), indent=indent, allow_nan=False)


def print_json(doc: Any, indent: int | None = None) -> None:
  """Print ``doc`` as the one JSON document of a command's stdout."""
  sys.stdout.write(dumps(doc, indent) + "\n")
  sys.stdout.flush()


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
