"""Shared CLI flag types."""

from typing import Annotated

import tyro

JsonFlag = Annotated[bool, tyro.conf.arg(name="json", help="print JSON instead of a table")]
"""`--json`: machine-readable output (keys documented in docs/cli.md)."""
