"""tyro's rejections of a command line as the one error line of the CLI contract.

tyro rejects a bad command line (an unknown flag, a value of the wrong type, a required flag left
out) by printing a box of 5 to 15 lines on stderr and raising ``SystemExit(2)``. Inside
:func:`one_line_parse_errors` each rejection becomes an :class:`omnistair.errors.UsageError` naming
the flag and the problem, which :func:`omnistair.cli.main.run` prints as one line,
``omnistair <command>: error: <message>``, with exit code 2:

- ``--seconds: 'abc' is not a float``
- ``unrecognized flag --polcy (did you mean --policy?)``
- ``missing required flag --bag``

The messages come from tyro's parse-error hook (``tyro._errors.on_parse_error``, experimental,
tyro >= 1.0), whose events say which argument failed and how. A rejection the hook does not
describe (a tyro without the hook, an event of a later tyro) is caught as tyro's box on its way to
stderr and reduced to the text of its first section on one line.
"""

from __future__ import annotations

import contextlib
import difflib
import io
import re
import sys
from typing import Any, Callable, Iterator

from omnistair.errors import UsageError

_TYPE_NAMES = {"INT": ("an integer", int), "FLOAT": ("a float", float)}
"""tyro's metavar word of a number flag -> what its values must be, and their parser."""
_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_QUOTED = re.compile(r"'([^']*)'")
_BOX_RULE = re.compile(r"^[─━\s]+$")


def flag_names_in_help(help_text: str) -> list[str]:
  """The flags an options box of tyro's help lists (each entry's first line: ``--a, --no-a``)."""
  flags: list[str] = []
  for line in _ANSI.sub("", help_text).splitlines():
    body = line.strip().strip("│").strip()
    if re.match(r"^(│| ) -", line):  # an entry starts in the first column of the box
      head = re.split(r"\s{2,}", body)[0]  # the flags and metavar, before a description beside them
      flags += [f for f in re.findall(r"(?<![\w-])--[a-z0-9][a-z0-9._-]*", head) if f != "--help"]
  return list(dict.fromkeys(flags))


def known_flags(fn: Callable, prog: str) -> list[str]:
  """Every flag of the command ``fn``, read from its ``--help`` (only on the way to an error)."""
  import tyro

  from omnistair.cli.helptext import for_tyro

  out = io.StringIO()
  with contextlib.redirect_stdout(out):
    try:
      tyro.cli(for_tyro(fn), args=["--help"], prog=prog)
    except SystemExit:
      pass
  return flag_names_in_help(out.getvalue())


def unrecognized(tokens: list[str], flags: Callable[[], list[str]]) -> str:
  """The message for command-line ``tokens`` no flag takes, with the nearest known flag of each."""
  unknown = [t.split("=", 1)[0] for t in tokens if t.startswith("-")]
  if not unknown:
    return f"unexpected argument{'s' if len(tokens) > 1 else ''} {' '.join(repr(t) for t in tokens)}"
  known = flags()
  parts = []
  for flag in dict.fromkeys(unknown):
    near = [f for f in known if len(flag) > 3 and (f.startswith(flag) or f.endswith(flag[2:]))]
    if not near:  # the closest name, compared without the dashes every flag shares
      names = {f.lstrip("-"): f for f in known}
      near = [names[n] for n in difflib.get_close_matches(flag.lstrip("-"), list(names), n=1, cutoff=0.7)]
    parts.append(f"{flag} (did you mean {near[0]}?)" if near else flag)
  return f"unrecognized flag{'s' if len(parts) > 1 else ''} {', '.join(parts)}"


def bad_value(message: str, metavar: str) -> str | None:
  """"'abc' is not a float" for tyro's conversion ``message`` of a number flag (metavar ``FLOAT``,
  ``[INT [INT ...]]``, ``{None}|FLOAT``) that quotes the values; None for another flag or message."""
  kinds = {w for w in re.findall(r"[A-Z]+", metavar) if w in _TYPE_NAMES}
  values = _QUOTED.findall(message)
  if len(kinds) != 1 or not values:
    return None
  name, parse = _TYPE_NAMES[kinds.pop()]

  def parses(v: str) -> bool:
    try:
      parse(v)
    except ValueError:
      return False
    return True

  bad = next((v for v in values if not parses(v)), values[-1])
  return f"{bad!r} is not {name}"


def _flag(arg: Any) -> str:
  return arg.display_name()


def describe(event: Any, flags: Callable[[], list[str]]) -> str | None:
  """One line for tyro's parse-error ``event``; None for an event this module does not know."""
  from tyro import _errors as te

  if isinstance(event, te.MissingArgs):
    if event.unrecognized_tokens:  # a misspelt required flag: the misspelling is the news
      return unrecognized(list(event.unrecognized_tokens), flags)
    names = [_flag(a.arg) for a in event.missing_arguments]
    return f"missing required flag{'s' if len(names) > 1 else ''} {', '.join(names)}"
  if isinstance(event, te.UnrecognizedArgs):
    return unrecognized(list(event.tokens), flags)
  if isinstance(event, te.InstantiationFailure):
    message = " ".join(str(event.message).split())
    if event.argument is None:
      return message
    bad = bad_value(message, str(event.argument.lowered.metavar))
    return f"{_flag(event.argument)}: {bad or message}"
  if isinstance(event, te.InvalidChoice):
    return f"{_flag(event.argument)}: {event.value!r} is not one of {', '.join(map(str, event.choices))}"
  if isinstance(event, te.BadValue):
    if event.reason == "too_few_values":
      n = event.argument.lowered.nargs
      return f"{_flag(event.argument)} needs {n if isinstance(n, int) else 'a'} value{'s' if n != 1 else ''}"
    return f"{_flag(event.argument)} takes no value, got {event.offending_value!r}"
  if isinstance(event, te.MutexConflict):
    return f"{event.first_token} and {event.second_token} cannot be given together"
  return None


def box_line(box: str) -> str:
  """tyro's error box (UTF-8 or ASCII) reduced to one line: the text of its first section, or its
  title when that is empty."""
  lines = [x.strip() for x in _ANSI.sub("", box).strip("\n").splitlines()]
  title = lines[0].strip("╭╮─ ") if lines else ""
  section: list[str] = []
  for line in lines[1:]:
    body = line.strip("│╰╯ ")
    if _BOX_RULE.match(body) or line.startswith("╰"):
      if section:
        break
      continue  # the ASCII box's rule under its title
    section.append(body)
  return " ".join(" ".join(section).split()) or title or "invalid command line"


def looks_like_box(text: str) -> bool:
  """Whether ``text`` is a box of tyro's: a rounded corner first, or (ASCII) a rule under the title."""
  lines = _ANSI.sub("", text).lstrip("\n").splitlines()
  return bool(lines) and (lines[0].startswith("╭") or (len(lines) > 1 and bool(re.fullmatch(r" -{5,} ", lines[1]))))


class _BoxCatcher(io.TextIOBase):
  """A stderr that keeps back a write of a box (:func:`looks_like_box`, or any write once
  :attr:`armed`) and passes everything else on; a kept box is passed on too at the next write or by
  :meth:`release`."""

  def __init__(self, stream):
    super().__init__()
    self.stream = stream
    self.box = ""
    self.armed = False
    """Set when tyro is known to print its box next (its parse-error hook fired)."""

  def write(self, text: str) -> int:
    if self.box and text == "\n":  # print()'s line end after the box
      self.box += text
      return len(text)
    self.release()
    if self.armed or looks_like_box(text):
      self.box, self.armed = text, False
      return len(text)
    return self.stream.write(text)

  def release(self) -> None:
    if self.box:
      box, self.box = self.box, ""
      self.stream.write(box)

  def flush(self) -> None:
    self.stream.flush()

  def isatty(self) -> bool:
    return self.stream.isatty()

  def fileno(self) -> int:
    return self.stream.fileno()

  @property
  def encoding(self) -> str:
    return getattr(self.stream, "encoding", "utf-8")


def _hook_registry() -> Callable | None:
  try:
    from tyro import _errors
  except ImportError:
    return None
  return getattr(_errors, "on_parse_error", None)


@contextlib.contextmanager
def one_line_parse_errors(fn: Callable, prog: str) -> Iterator[None]:
  """Inside the block, tyro's rejection of the command line of ``fn`` (named ``prog``) raises a
  one-line :class:`UsageError` instead of printing tyro's box (see the module doc)."""
  registry = _hook_registry()
  stderr = sys.stderr
  catcher = _BoxCatcher(stderr)

  def on_parse_error(event: Any) -> None:
    try:
      message = describe(event, lambda: known_flags(fn, prog))
    except (AttributeError, TypeError, ImportError):  # an event of another shape than tyro 1.0's
      message = None
    if message:
      raise UsageError(message)
    catcher.armed = True  # tyro prints its box next: catch it
    sys.stderr = catcher

  try:
    with contextlib.ExitStack() as stack:
      if registry is not None:
        stack.enter_context(registry(on_parse_error))
      else:
        stack.enter_context(contextlib.redirect_stderr(catcher))
      try:
        yield
      finally:
        if sys.stderr is catcher:
          sys.stderr = stderr
  except SystemExit as e:
    if e.code == 2 and catcher.box:
      box, catcher.box = catcher.box, ""
      raise UsageError(box_line(box)) from None
    raise
  finally:
    catcher.release()
