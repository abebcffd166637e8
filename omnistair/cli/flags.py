"""Shared CLI flag types and checks."""

import math
from pathlib import Path
from typing import Annotated

import tyro

from omnistair.errors import UsageError

JsonFlag = Annotated[bool, tyro.conf.arg(name="json", help="print JSON instead of a table")]
"""`--json`: machine-readable output (keys documented in docs/cli.md)."""
JsonLineFlag = Annotated[bool, tyro.conf.arg(name="json", help="print the JSON on one line")]
"""`--json` of a command whose output is JSON either way (one document on stdout)."""


def comma_list(text: str) -> tuple[str, ...]:
  """Items of a comma-separated flag value, stripped, blanks dropped ("a, b," -> ("a", "b"))."""
  return tuple(x.strip() for x in text.split(",") if x.strip())


def check_positive(flag: str, value: float | int | None, minimum: float = 0.0, strict: bool = True) -> None:
  """UsageError unless ``value`` is finite and above (``strict``) or at least ``minimum``; None passes."""
  if value is None:
    return
  if not math.isfinite(value) or not (value > minimum if strict else value >= minimum):
    raise UsageError(f"{flag} must be {'>' if strict else '>='} {minimum:g}, got {value}")


def check_stair_cases(heights: tuple[float, ...], tread: float, duration_s: float, settle_s: float) -> None:
  """The flags of the safe stepping evaluation (`loco eval`, `deploy eval`): risers, tread, durations."""
  if not heights:
    raise UsageError("--heights needs at least one riser height")
  for h in heights:
    check_positive("--heights", h)
  check_positive("--tread", tread)
  check_positive("--duration-s", duration_s)
  check_positive("--settle-s", settle_s, strict=False)
  if settle_s >= duration_s:
    raise UsageError(f"--settle-s ({settle_s}) must be shorter than --duration-s ({duration_s})")



def terrain_or_demo(terrain_spec: Path | None):
  """The TerrainSpec of a ``--terrain-spec`` flag: the YAML/JSON file's, or the built-in demo course for None."""
  from omnistair.sim.courses import DEMO_COURSE
  from omnistair.terrain.spec_file import load_terrain

  return load_terrain(DEMO_COURSE if terrain_spec is None else terrain_spec)
