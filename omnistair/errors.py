"""The errors and warnings that name a problem with what a user gave (no dependencies).

The command line (omnistair.cli.main) prints a :class:`UserError` as one line,
``omnistair <command>: error: <message>``, without a traceback, and exits with 2; an
:class:`InputWarning` as ``omnistair <command>: warning: <message>``. Any other exception is an
internal failure (exit 1, with its traceback).
"""


class UserError(Exception):
  """Something the user gave (a flag value, a file, a combination of flags) cannot be used; the
  message says what and, for a file, which one."""


class InputFileError(UserError, ValueError):
  """A dataset, checkpoint, model, terrain spec, bag or other input the user gave is missing or
  malformed; the message names the problem and the file."""


class UsageError(UserError, ValueError):
  """A flag value or a combination of flags is invalid (e.g. a negative duration, an unknown task)."""


class InputWarning(UserWarning):
  """An input is usable but looks wrong (e.g. a stair riser above 0.5 m); the message says why."""
