"""Checks of the CLI contract shared by the command tests (strict JSON, the one-line error)."""

import json


def strict_json(text: str):
  """json.loads that rejects NaN and Infinity (RFC 8259)."""
  def reject(name):
    raise ValueError(f"{name} is not JSON")

  return json.loads(text, parse_constant=reject)


def one_error_line(err: str, command: str, *parts: str) -> None:
  """``err`` is exactly one ``omnistair <command>: error: ...`` line naming every one of ``parts``."""
  assert err.startswith(f"omnistair {command}: error: ") and err.count("\n") == 1, err
  assert "Traceback" not in err and all(p in err for p in parts), err
