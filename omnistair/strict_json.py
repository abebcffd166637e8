"""Strict JSON (RFC 8259) of results: NaN and infinities become null (no dependencies).

``json.dumps`` writes NaN and Infinity by default, which strict parsers (JavaScript, jq, Go, serde)
reject; every JSON document omnistair prints or writes goes through :func:`dumps`.
"""

from __future__ import annotations

import json
import math
from pathlib import PurePath
from typing import Any


def json_safe(obj: Any) -> Any:
  """``obj`` as plain JSON data: NaN and +-inf as None, numpy / torch scalars and arrays as numbers
  and lists, tuples as lists, paths as strings. Anything else that json cannot encode raises TypeError."""
  if obj is None or isinstance(obj, (bool, str, int)):
    return obj
  if isinstance(obj, float):
    return obj if math.isfinite(obj) else None
  if isinstance(obj, dict):
    return {k if isinstance(k, str) else str(k): json_safe(v) for k, v in obj.items()}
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
