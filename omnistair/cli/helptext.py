"""Help text of the commands: docstrings as tyro shows them, wrapped to the terminal.

tyro prints a command's description as one unwrapped line per paragraph and keeps the line
breaks of a multi-line ``Args:`` entry (the continuation line starts with a space), which leaves
a word or two alone on a line. :func:`for_tyro` gives tyro a copy of the command whose ``Args:``
entries are one line each (tyro's table wraps them), and :func:`print_help` wraps the description
to the terminal width with no single word on a paragraph's last line.
"""

from __future__ import annotations

import contextlib
import inspect
import io
import re
import shutil
import sys
import textwrap
import types
from typing import Callable

MAX_WIDTH = 100
"""Descriptions wrap at the terminal width, at most this many columns."""
_MARKER = "@@omnistair-description@@"


def join_arg_continuations(doc: str) -> str:
  """``doc`` (dedented) with each ``Args:`` entry's continuation lines joined to the entry's line."""
  out: list[str] = []
  section_indent: int | None = None  # indentation of the "Args:" line while inside the section
  entry_indent: int | None = None
  for line in doc.splitlines():
    indent = len(line) - len(line.lstrip())
    if line.strip() in ("Args:", "Arguments:"):
      section_indent, entry_indent = indent, None
      out.append(line)
      continue
    if section_indent is not None and line.strip():
      if indent <= section_indent:
        section_indent = None  # the next section ("Returns:") or text after it
      elif entry_indent is None or indent <= entry_indent:
        entry_indent = indent
      else:
        out[-1] = f"{out[-1].rstrip()} {line.strip()}"
        continue
    out.append(line)
  return "\n".join(out)


def for_tyro(fn: Callable) -> Callable:
  """A copy of the function ``fn`` whose docstring has one-line ``Args:`` entries (see module doc)."""
  doc = inspect.getdoc(fn)
  if not isinstance(fn, types.FunctionType) or not doc:
    return fn
  g = types.FunctionType(fn.__code__, fn.__globals__, fn.__name__, fn.__defaults__, fn.__closure__)
  g.__kwdefaults__ = fn.__kwdefaults__
  g.__annotations__ = dict(fn.__annotations__)
  g.__module__, g.__qualname__ = fn.__module__, fn.__qualname__
  g.__doc__ = join_arg_continuations(doc)
  return g


def fill_without_orphans(text: str, width: int, min_width: int = 40) -> list[str]:
  """``text`` wrapped to at most ``width`` columns with two or more words on the last line: the
  previous line's last word moves down when it fits, else the text wraps narrower (down to
  ``min_width``)."""
  def wrap(w: int) -> list[str]:
    return textwrap.wrap(text, w, break_on_hyphens=False)

  def orphan(lines: list[str]) -> bool:
    return len(lines) >= 2 and len(lines[-1].split()) == 1

  lines = wrap(width)
  if not orphan(lines) or len(text.split()) < 4:
    return lines
  prev = lines[-2].split()
  if len(prev) >= 2 and len(prev[-1]) + 1 + len(lines[-1]) <= width:
    return lines[:-2] + [" ".join(prev[:-1]), f"{prev[-1]} {lines[-1]}"]
  for w in range(width - 1, min_width - 1, -1):
    if not orphan(narrower := wrap(w)):
      return narrower
  return lines


def description(fn: Callable) -> str:
  """The description of ``fn``'s docstring (the text before ``Args:``)."""
  import docstring_parser

  return docstring_parser.parse(inspect.getdoc(fn) or "").description or ""


def wrap_description(text: str, width: int) -> str:
  """Paragraphs (blank-line separated) of ``text`` re-wrapped to ``width``; list items ("- ", "* ")
  start new lines with a hanging indent."""
  paragraphs = []
  for par in text.strip().split("\n\n"):
    items: list[str] = []
    for line in par.splitlines():
      s = line.strip()
      if s[:2] in ("- ", "* ") or not items:
        items.append(s)
      else:
        items[-1] += " " + s
    lines = []
    for item in items:
      hang = "  " if item[:2] in ("- ", "* ") else ""
      filled = fill_without_orphans(item, width - len(hang))
      lines += [filled[0]] + [hang + x for x in filled[1:]]
    paragraphs.append("\n".join(lines))
  return "\n\n".join(paragraphs)


_ANSI = re.compile(r"\x1b\[[0-9;]*m")


def wrap_usage(line: str, width: int) -> str:
  """tyro's one-line usage wrapped at ``width``, breaking only between bracketed groups, later lines
  indented under the first flag."""
  groups, depth, cur = [], 0, ""
  for ch in line:
    depth += (ch in "[{(") - (ch in "]})")
    if ch == " " and depth == 0:
      groups.append(cur)
      cur = ""
    else:
      cur += ch
  groups.append(cur)
  head = next((k for k, g in enumerate(groups) if g.startswith(("[", "--"))), len(groups))
  flags: list[str] = []
  for g in groups[head:]:  # a metavar stays with its flag ("--checkpoint STR")
    if flags and not g.startswith(("[", "-")):
      flags[-1] += " " + g
    else:
      flags.append(g)
  groups = groups[:head] + flags
  visible = lambda t: len(_ANSI.sub("", t))
  head = next((k for k, g in enumerate(groups) if g.startswith(("[", "--"))), len(groups))
  first = " ".join(groups[:head])
  lines, cur = [], first
  indent = " " * (visible(first) + 1)
  for g in groups[head:]:
    if visible(cur) + 1 + visible(g) > width and cur.strip() and cur != first:
      lines.append(cur)
      cur = indent + g
    else:
      cur = f"{cur} {g}"
  lines.append(cur)
  return "\n".join(lines)


def reflow_orphans(text: str) -> str:
  """tyro's options box with every flag entry whose last line would hold a single word (mostly a
  default, "(default:" / "True)") re-wrapped a little narrower so that it holds two or more.

  The description column is that of ``-h, --help``; a re-wrapped entry is printed without colours.
  """
  lines = text.split("\n")
  plain = [_ANSI.sub("", x) for x in lines]
  h = next((i for i, x in enumerate(plain) if "-h, --help" in x and "show this help" in x), None)
  if h is None:
    return text
  left, col = plain[h].index("-h, --help"), plain[h].index("show this help")
  border = plain[h].endswith("│")
  end = len(plain[h]) - 2 if border else len(plain[h])

  def is_flag(i: int) -> bool:
    return len(plain[i]) > left and plain[i][left] == "-" and not plain[i][:left].strip(" │")

  def is_continuation(i: int) -> bool:
    x = plain[i]
    return len(x) > col and not x[:col].strip(" │") and x[col:end].strip() != "" and x[:1] in ("│", " ")

  out, i = [], 0
  while i < len(lines):
    if not is_flag(i):
      out.append(lines[i])
      i += 1
      continue
    j = i + 1
    while j < len(lines) and not is_flag(j) and is_continuation(j):
      j += 1
    inline = plain[i][col:end].strip() != "" and plain[i][col - 1] == " "  # description beside the flag
    parts = ([plain[i][col:end]] if inline else []) + [plain[k][col:end] for k in range(i + 1, j)]
    words = " ".join(parts).split()
    if len(parts) > 1 and len(parts[-1].split()) == 1 and len(words) >= 3:
      filled = fill_without_orphans(" ".join(words), end - col, min_width=max(20, (end - col) // 2))
      pad = lambda t: t.ljust(end) + (" │" if border else "")
      new = [pad(plain[i][:col] + filled[0])] if inline else [lines[i]]
      new += [pad(("│" if border else "").ljust(col) + x) for x in (filled[1:] if inline else filled)]
      out += new
    else:
      out += lines[i:j]
    i = j
  return "\n".join(out)


class _Capture(io.StringIO):
  """Collects the help; reports the real stdout's tty-ness and encoding, from which tyro picks its
  colours and box characters."""

  def __init__(self, like):
    super().__init__()
    self._like = like

  def isatty(self) -> bool:
    return self._like.isatty()

  @property
  def encoding(self) -> str | None:
    return getattr(self._like, "encoding", None)


def print_help(fn: Callable, prog: str, args: list[str]) -> int:
  """Print tyro's help of ``fn`` with its description wrapped to the terminal; returns the exit code."""
  import tyro

  width = max(40, min(shutil.get_terminal_size().columns, MAX_WIDTH))
  cap = _Capture(sys.stdout)
  code = 0
  with contextlib.redirect_stdout(cap):
    try:
      tyro.cli(for_tyro(fn), args=args, prog=prog, description=_MARKER)
    except SystemExit as e:
      code = e.code if isinstance(e.code, int) else 0
  usage, _, text = cap.getvalue().partition("\n")
  text = wrap_usage(usage, width) + "\n" + reflow_orphans(text)
  desc = wrap_description(description(fn), width)
  text = text.replace(_MARKER + "\n", desc + "\n" if desc else "")
  sys.stdout.write(text)
  sys.stdout.flush()
  return code
