"""What several `omnistair recon` commands share: labelled path lists, and ValueErrors as user errors."""

from __future__ import annotations

import contextlib
from typing import Iterator

from omnistair.cli.flags import comma_list
from omnistair.errors import UsageError, UserError


def labelled(items: str, labels: str | None, least: int, what: str) -> dict[str, str]:
  """{label: path} of the comma-separated ``items`` named by ``labels`` (default: the paths); UsageError
  unless there are ``least`` (1 or 2) or more of them and as many distinct labels."""
  paths = list(comma_list(items))
  names = paths if labels is None else [x.strip() for x in labels.split(",")]
  if len(paths) < least or len(names) != len(paths) or len(set(names)) != len(names):
    raise UsageError(f"need {('one', 'two')[least - 1]} or more {what} and as many distinct labels; "
                     f"got {len(paths)} {what}, labels {names}")
  return dict(zip(names, paths))


@contextlib.contextmanager
def values_are_user_errors() -> Iterator[None]:
  """Inside, a ValueError is a :class:`UsageError` (the one-line error of the CLI): the recon library
  raises ValueError for a value it cannot use (a flag's value, a graph it cannot pad, too few frames)."""
  try:
    yield
  except ValueError as e:
    if isinstance(e, UserError):
      raise
    raise UsageError(str(e)) from e
