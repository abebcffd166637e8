"""The CLI contract: one error line and exit 2 for user errors, 1 for internal failures, --debug,
--version, strict JSON on stdout with everything else on stderr, help text that fits the terminal."""

import dataclasses
import importlib
import inspect
import json
import math
import os
import re
import subprocess
import sys
import textwrap
import typing
from importlib import metadata

import numpy as np
import pytest

import omnistair
from omnistair.cli.main import COMMANDS, main
from omnistair.cli.output import dumps, json_safe, print_json, quiet, stdout_to_stderr

FAKE = '''
import warnings

from omnistair.errors import InputFileError, InputWarning, UsageError

def fake(kind: str = "ok", undocumented: int = 0) -> int:
  """A command for the tests.

  Args:
    kind: what to do.
  """
  if kind == "input":
    raise InputFileError("/data/x.yaml: malformed\\n  on two lines")
  if kind == "usage":
    raise UsageError("--frames must be > 0, got -1")
  if kind == "oserror":
    open("/nonexistent-dir/x.txt")
  if kind == "bug":
    raise RuntimeError("an internal failure")
  if kind == "exit":
    raise SystemExit("a message")
  if kind == "warn":
    warnings.warn("riser of 0.6 m", InputWarning)
    warnings.warn("riser of 0.6 m", InputWarning)
  print("done")
  return 0
'''


@pytest.fixture
def fake_command(tmp_path, monkeypatch):
  (tmp_path / "omnistair_fake_cmd.py").write_text(FAKE)
  monkeypatch.syspath_prepend(str(tmp_path))
  monkeypatch.setitem(COMMANDS, "fake", ("omnistair_fake_cmd:fake", "a test command"))
  monkeypatch.delenv("OMNISTAIR_DEBUG", raising=False)
  return "fake"


def test_version_is_the_package_version(capsys):
  assert main(["--version"]) == 0
  assert capsys.readouterr().out.strip() == f"omnistair {omnistair.__version__}"
  assert omnistair.__version__ == metadata.version("omnistair")


def test_user_errors_are_one_line_on_stderr_with_exit_2(fake_command, capsys):
  assert main(["fake", "--kind", "input"]) == 2
  out, err = capsys.readouterr()
  assert out == "" and err == "omnistair fake: error: /data/x.yaml: malformed on two lines\n"
  assert main(["fake", "--kind", "usage"]) == 2
  assert capsys.readouterr().err == "omnistair fake: error: --frames must be > 0, got -1\n"
  assert main(["fake", "--kind", "oserror"]) == 2  # a path that does not exist: the user's, not a bug
  assert capsys.readouterr().err == "omnistair fake: error: No such file or directory: /nonexistent-dir/x.txt\n"
  assert main(["fake", "--kind", "exit"]) == 2
  assert capsys.readouterr().err == "omnistair fake: error: a message\n"
  assert main(["fake", "--kind", "ok"]) == 0 and capsys.readouterr().out == "done\n"


def test_debug_shows_the_traceback(fake_command, capsys, monkeypatch):
  assert main(["fake", "--kind", "usage", "--debug"]) == 2
  err = capsys.readouterr().err
  assert "Traceback" in err and err.endswith("omnistair fake: error: --frames must be > 0, got -1\n")
  monkeypatch.setenv("OMNISTAIR_DEBUG", "1")
  assert main(["fake", "--kind", "input"]) == 2
  assert "Traceback" in capsys.readouterr().err


def test_internal_failures_exit_1_with_their_traceback(fake_command, capsys):
  assert main(["fake", "--kind", "bug"]) == 1
  err = capsys.readouterr().err
  assert "Traceback" in err and "RuntimeError: an internal failure" in err
  assert err.splitlines()[-1].startswith("omnistair fake: internal error: RuntimeError: an internal failure")


def test_parse_errors_exit_2(fake_command, capsys):
  assert main(["fake", "--nope", "1"]) == 2
  assert main(["bench", "lidar", "--frames", "x"]) == 2
  assert main(["nope"]) == 2
  assert "omnistair: error: unknown command 'nope'" in capsys.readouterr().err


def test_input_warnings_are_lines_on_stderr_each_time(fake_command, capsys):
  assert main(["fake", "--kind", "warn"]) == 0
  out, err = capsys.readouterr()
  assert out == "done\n"
  assert err == "omnistair fake: warning: riser of 0.6 m\n" * 2


def _subprocess(*args):
  env = dict(os.environ)
  env.pop("OMNISTAIR_DEBUG", None)
  return subprocess.run([sys.executable, "-m", "omnistair.cli.main", *args], capture_output=True, text=True,
                        timeout=300, env=env)


@pytest.mark.parametrize("args,message", [
  (("bench", "soak", "--minutes", "0.01"), "omnistair bench soak: error: --minutes must cover at least"),
  (("loco", "eval"), "omnistair loco eval: error: give --checkpoint FILE, or --policy zero"),
  (("record", "--out", "{tmp}/bag", "--seconds", "-3"), "omnistair record: error: --seconds must be a positive"),
])
def test_commands_that_used_other_formats_give_the_one_line(args, message, tmp_path):
  r = _subprocess(*(a.format(tmp=tmp_path) for a in args))
  assert r.returncode == 2 and r.stdout == ""
  assert r.stderr.startswith(message) and len(r.stderr.splitlines()) == 1, r.stderr
  assert not (tmp_path / "bag").exists()


def test_json_safe_maps_non_finite_numbers_to_null():
  doc = {"a": float("nan"), "b": [1.0, float("inf"), -float("inf")], "c": np.float32(0.5), "d": np.arange(3),
         "e": (np.int64(2), np.bool_(True)), "f": np.array([np.nan, 1.0]), 3: "int key"}
  assert json_safe(doc) == {"a": None, "b": [1.0, None, None], "c": 0.5, "d": [0, 1, 2], "e": [2, True],
                            "f": [None, 1.0], "3": "int key"}
  text = dumps(doc)
  assert "NaN" not in text and "Infinity" not in text
  assert json.loads(text)["f"] == [None, 1.0]
  with pytest.raises(TypeError, match="object is not JSON data"):
    dumps({"x": object()})
  assert math.isnan(json.loads(json.dumps(float("nan"))))  # what json.dumps alone would have let through


def test_print_json_prints_one_document(capsys):
  print_json({"x": [1, float("nan")]}, indent=2)
  assert json.loads(capsys.readouterr().out) == {"x": [1, None]}


def test_stdout_to_stderr_moves_python_and_c_level_writes(capfd):
  print("before")
  with stdout_to_stderr():
    print("python print")
    os.write(1, b"fd write\n")
    sys.__stdout__.write("through the saved stream\n")
  print("after")
  out, err = capfd.readouterr()
  assert out == "before\nafter\n"
  assert "python print\n" in err and "fd write\n" in err and "through the saved stream\n" in err


def test_quiet_hides_python_and_c_level_writes_unless_verbose(capfd):
  with quiet():
    print("a table")
    os.write(1, b"fd write\n")
    os.write(2, b"fd warning\n")
    print("a warning", file=sys.stderr)
  print("after")
  assert capfd.readouterr() == ("after\n", "")
  with quiet(verbose=True):
    print("a table")
    os.write(2, b"fd warning\n")
  out, err = capfd.readouterr()
  assert out == "" and "a table\n" in err and "fd warning\n" in err


def test_quiet_shows_the_log_of_an_internal_failure_only(capfd):
  from omnistair.errors import UsageError

  with pytest.raises(RuntimeError):
    with quiet():
      print("what led to it")
      raise RuntimeError("a bug")
  assert capfd.readouterr() == ("", "what led to it\n")
  with pytest.raises(UsageError):
    with quiet():
      print("noise")
      raise UsageError("--x must be > 0")  # its one line says it all
  assert capfd.readouterr() == ("", "")


def _command(name):
  module, func = COMMANDS[name][0].split(":")
  return getattr(importlib.import_module(module), func)


def _flag_entries(help_text: str) -> dict[str, str]:
  """{--flag: its help text} from tyro's options box (a flag's entry runs until the next flag)."""
  entries: dict[str, str] = {}
  current = None
  for line in help_text.splitlines():
    body = line.strip().strip("│").strip()
    m = re.match(r"(-h, )?(--[a-z0-9-]+)", body)
    if m and re.match(r"^(│| ) -", line):  # a flag starts in the first column of the box
      current = m.group(2)
      entries[current] = body
    elif current and body and not body.startswith(("╰", "─", "-" * 5)):
      entries[current] += " " + body
  return entries


def _command_flags(name: str, entries: dict[str, str]) -> list[str]:
  """The flags of command ``name``: one per parameter, and for a config dataclass parameter (tyro's
  flags are its fields) every flag its help lists (not the rule under a group's description)."""
  fn = _command(name)
  hints = typing.get_type_hints(fn)
  flags = []
  for p in inspect.signature(fn).parameters:
    if dataclasses.is_dataclass(hints.get(p)):
      flags += [f for f in entries if f != "--help" and re.fullmatch(r"--[a-z0-9][a-z0-9-]*", f)]
    else:
      flags.append("--json" if p in ("json", "json_out") else "--" + p.replace("_", "-"))
  return flags


def _undescribed_flags(name: str, capsys) -> list[str]:
  """The flags of command ``name`` whose --help entry (at 80 columns) has no words beyond the flag,
  its metavar and its default."""
  assert main([*name.split(), "--help"]) == 0
  text = capsys.readouterr().out
  assert max(len(line) for line in text.splitlines()) <= 80
  entries = _flag_entries(text)
  metavar = re.compile(r"^[\[{A-Z][A-Za-z0-9{}\[\]|,._]*$")  # STR, {None}|PATH, {a,b}, [FLOAT [FLOAT ...]]
  missing = []
  for flag in _command_flags(name, entries):
    entry = entries.get(flag) or entries.get(flag.replace("--", "--no-", 1))
    assert entry is not None, (name, flag, list(entries))
    text_part = entry.rsplit(" (default:", 1)[0].removesuffix(" (required)")
    if not [w for w in text_part.split() if not w.startswith("-") and not metavar.match(w)]:
      missing.append(flag)
  return missing


@pytest.mark.parametrize("name", list(COMMANDS))
def test_every_flag_has_a_description_and_the_help_fits_80_columns(name, capsys, monkeypatch):
  monkeypatch.setenv("COLUMNS", "80")
  assert _undescribed_flags(name, capsys) == []


def _entry_lines(help_text: str) -> list[list[str]]:
  """The lines of each flag's entry in tyro's options box."""
  entries: list[list[str]] = []
  for line in help_text.splitlines():
    body = line.strip().strip("│").strip()
    if re.match(r"^(│| ) -", line):
      entries.append([body])
    elif entries and body and not line.strip().startswith(("╰", "─", "-" * 5)) and line[:1] in ("│", " "):
      entries[-1].append(body)
    else:
      entries.append([]) if entries and entries[-1] else None
  return [e for e in entries if e]


@pytest.mark.parametrize("name", list(COMMANDS))
@pytest.mark.parametrize("columns", ["80", "100"])
def test_no_help_entry_leaves_a_word_alone_on_its_last_line(name, columns, capsys, monkeypatch):
  monkeypatch.setenv("COLUMNS", columns)
  assert main([*name.split(), "--help"]) == 0
  for e in _entry_lines(capsys.readouterr().out):
    assert len(e) == 1 or len(e[-1].split()) > 1, e


def test_fill_without_orphans_moves_a_word_down_or_narrows():
  from omnistair.cli.helptext import fill_without_orphans

  assert fill_without_orphans("aaa bbb ccc (default: x/y/z.onnx)", 22) == ["aaa bbb ccc", "(default: x/y/z.onnx)"]
  assert fill_without_orphans("one two three four", 14) == ["one two", "three four"]
  assert fill_without_orphans("short text", 40) == ["short text"]


def test_a_flag_without_a_description_is_found(fake_command, capsys, monkeypatch):
  monkeypatch.setenv("COLUMNS", "80")
  assert _undescribed_flags(fake_command, capsys) == ["--undocumented"]


@pytest.mark.parametrize("name", ["loco train", "loco eval", "bench loco", "eval mapping", "replay"])
def test_descriptions_wrap_to_the_terminal_without_orphan_words(name, capsys, monkeypatch):
  from omnistair.cli.helptext import description

  monkeypatch.setenv("COLUMNS", "80")
  assert main([*name.split(), "--help"]) == 0
  lines = capsys.readouterr().out.splitlines()
  body = lines[2:lines.index(next(x for x in lines if "options" in x))]
  paragraphs = "\n".join(body).strip().split("\n\n")
  words = description(_command(name)).split()
  assert " ".join(" ".join(paragraphs).split()) == " ".join(words)  # the whole text, nothing cut
  for par in paragraphs:
    par_lines = par.splitlines()
    assert all(len(x) <= 80 for x in par_lines)
    if len(par_lines) > 1:
      assert len(par_lines[-1].split()) > 1, par  # no word alone on the last line


def test_arg_continuation_lines_are_joined():
  from omnistair.cli.helptext import join_arg_continuations

  doc = textwrap.dedent("""\
    Summary.

    Args:
      a: first line
        continued here.
      b: one line.

    Returns:
      nothing.""")
  assert join_arg_continuations(doc).splitlines()[3:5] == ["  a: first line continued here.", "  b: one line."]
  assert join_arg_continuations(doc).endswith("Returns:\n  nothing.")


def test_task_help_lists_the_registered_stair_tasks(capsys, monkeypatch):
  from omnistair.cli.loco import STAIR_TASKS

  monkeypatch.setenv("COLUMNS", "200")
  for name in ("loco train", "loco eval", "loco export", "bench loco"):
    assert main([*name.split(), "--help"]) == 0
    out = capsys.readouterr().out
    assert all(t in out for t in STAIR_TASKS), name


def test_the_json_helper_is_the_only_json_printer():
  """No command module prints json.dumps itself (every --json goes through cli.output)."""
  for module in {t.split(":")[0] for t, _ in COMMANDS.values()}:
    src = inspect.getsource(importlib.import_module(module))
    assert not re.search(r"print\((_?json)\.dumps", src), module
    assert "allow_nan" not in src, module


def test_no_cli_module_imports_a_private_name_of_another():
  """Helpers the commands share are public (cli.flags, cli.output), not one command module's ``_name``."""
  import pathlib

  pattern = re.compile(r"from omnistair\.cli\.[\w.]+ import ([^\n]+)")
  for path in pathlib.Path(omnistair.__file__).parent.joinpath("cli").rglob("*.py"):
    for names in pattern.findall(path.read_text()):
      private = [n.split(" as ")[0].strip() for n in names.strip("()").split(",")]
      assert not [n for n in private if n.startswith("_")], (path.name, names)


def test_shared_helpers_of_the_commands():
  from omnistair.cli.flags import terrain_or_demo
  from omnistair.cli.output import two_decimals
  from omnistair.sim.courses import demo_course

  assert two_decimals(None) == "-" and two_decimals(1.234) == "1.23"
  assert terrain_or_demo(None) == demo_course()


def test_the_command_list_says_replay_reads_ros1_and_ros2_bags(capsys):
  assert main(["--help"]) == 0
  line = next(x for x in capsys.readouterr().out.splitlines() if x.strip().startswith("replay "))
  assert "ROS 1" in line and "ROS 2" in line and len(line) <= 80
