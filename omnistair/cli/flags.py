"""Shared CLI flag types."""

from typing import Annotated

import tyro

JsonFlag = Annotated[bool, tyro.conf.arg(name="json", help="print JSON instead of a table")]
"""`--json`: machine-readable output (keys documented in docs/cli.md)."""
JsonLineFlag = Annotated[bool, tyro.conf.arg(name="json", help="print the JSON on one line")]
"""`--json` of a command whose output is JSON either way (one document on stdout)."""


def comma_list(text: str) -> tuple[str, ...]:
  """Items of a comma-separated flag value, stripped, blanks dropped ("a, b," -> ("a", "b"))."""
  return tuple(x.strip() for x in text.split(",") if x.strip())
