"""The one base of the errors that name a problem with a user's file or input (no dependencies)."""


class InputFileError(ValueError):
  """A dataset, checkpoint, model, terrain spec or input the user gave is missing or malformed; the
  message names the problem. The command line prints it without a traceback and exits with 2."""
