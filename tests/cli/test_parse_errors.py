"""tyro's rejections of a command line as the contract's one error line, for every command: an
unknown flag, a value of the wrong type, a required flag left out (omnistair.cli.parse_errors)."""

import importlib
import inspect
import io
import pathlib
import typing

import pytest

from contract_checks import one_error_line
from omnistair.cli import parse_errors
from omnistair.cli.main import COMMANDS, main


def _command(name):
  module, func = COMMANDS[name][0].split(":")
  return getattr(importlib.import_module(module), func)


def _parameters(name):
  fn = _command(name)
  hints = typing.get_type_hints(fn)
  return [(p, hints.get(p), v.default is inspect.Parameter.empty) for p, v in inspect.signature(fn).parameters.items()]


def _flag(param: str) -> str:
  return "--" + param.replace("_", "-")


def _required_flags(name) -> list[str]:
  """Flags with a placeholder value for each required parameter of ``name`` that is a path or text
  (a config dataclass's required fields are left out)."""
  args = []
  for p, hint, required in _parameters(name):
    if required and (hint in (str, pathlib.Path) or typing.get_origin(hint) is tuple):
      args += [_flag(p), "x"]
  return args


def _error(capsys, *args) -> str:
  assert main(list(args)) == 2
  out, err = capsys.readouterr()
  assert out == ""
  return err


@pytest.mark.parametrize("name", list(COMMANDS))
def test_an_unknown_flag_is_one_line_and_exit_2(name, capsys):
  err = _error(capsys, *name.split(), *_required_flags(name), "--no-such-flag-here", "1")
  one_error_line(err, name, "unrecognized flag --no-such-flag-here")


def _number_flags(name):
  return [(p, hint) for p, hint, _ in _parameters(name) if hint in (int, float)]


@pytest.mark.parametrize("name", [n for n in COMMANDS if _number_flags(n)])
def test_a_number_flag_given_text_is_one_line_naming_the_flag(name, capsys):
  param, hint = _number_flags(name)[0]
  err = _error(capsys, *name.split(), *_required_flags(name), _flag(param), "abc")
  kind = "an integer" if hint is int else "a float"
  one_error_line(err, name, f"{_flag(param)}: 'abc' is not {kind}")


def _required(name):
  return [_flag(p) for p, _, req in _parameters(name) if req]


@pytest.mark.parametrize("name", [n for n in COMMANDS if n != "recon train" and _required(n)])
def test_a_missing_required_flag_is_one_line_naming_it(name, capsys):
  required = _required(name)
  err = _error(capsys, *name.split())
  one_error_line(err, name, f"missing required flag{'s' if len(required) > 1 else ''} {', '.join(required)}")


@pytest.mark.parametrize("args,message", [
  (("deploy", "sim", "--polcy", "x"), "unrecognized flag --polcy (did you mean --policy?)"),
  (("bench", "lidar", "--frame", "3"), "unrecognized flag --frame (did you mean --frames?)"),
  (("recon", "train", "--data", "x", "--stepz", "3"), "unrecognized flag --stepz (did you mean --steps?)"),
  (("replay", "--bag", "x", "--seconds", "3"), "unrecognized flag --seconds\n"),  # nothing near it
  (("recon", "train"), "missing required flag --data"),  # a field of the command's config dataclass
  (("convert",), "missing required flags --clouds, --out"),
  (("loco", "eval", "--heights", "0.1", "a"), "--heights: 'a' is not a float"),
  (("bench", "lidar", "--frames"), "--frames needs 1 value"),
  (("bench", "lidar", "3"), "unexpected argument '3'"),
])
def test_the_line_names_the_flag_and_the_problem(args, message, capsys):
  one_error_line(_error(capsys, *args), " ".join(args[:2]) if args[0] in ("deploy", "bench", "recon", "loco")
                 else args[0], message)


def test_help_still_prints_and_exits_0(capsys):
  assert main(["deploy", "sim", "--help"]) == 0
  out, err = capsys.readouterr()
  assert out.startswith("usage: omnistair deploy sim") and "--policy" in out and err == ""


def test_debug_shows_the_traceback_of_a_parse_error(capsys):
  err = _error(capsys, "bench", "lidar", "--frames", "x", "--debug")
  assert "Traceback" in err and err.endswith("omnistair bench lidar: error: --frames: 'x' is not an integer\n")


def test_without_tyros_hook_the_box_is_reduced_to_its_first_section(capsys, monkeypatch):
  monkeypatch.setattr(parse_errors, "_hook_registry", lambda: None)
  err = _error(capsys, "bench", "lidar", "--frames", "x")
  one_error_line(err, "bench lidar", "--frames", "'x'")
  err = _error(capsys, "replay")
  one_error_line(err, "replay", "--bag")


def test_box_line_and_the_catcher_pass_other_writes_on():
  box = ("╭─ Value error ─────────╮\n│ Error parsing --x:    │\n│   bad value 'q'       │\n"
         "│ ───────────────────── │\n│ Argument helptext:    │\n╰───────────────────────╯")
  assert parse_errors.box_line(box) == "Error parsing --x: bad value 'q'"
  assert parse_errors.box_line("╭─ Title ─╮\n╰─────────╯") == "Title"
  stream = io.StringIO()
  catcher = parse_errors._BoxCatcher(stream)
  catcher.write("a line\n")
  catcher.write(box)
  catcher.write("\n")
  assert stream.getvalue() == "a line\n" and catcher.box == box + "\n"
  catcher.write("next\n")  # not tyro's last word: the box goes out as it was
  assert stream.getvalue() == "a line\n" + box + "\nnext\n"


def test_flag_names_in_help_reads_the_options_box():
  text = ("╭─ options ─────────────────────────────────╮\n"
          "│ -h, --help        show this help message  │\n"
          "│ --seconds FLOAT   simulated seconds; see  │\n"
          "│                   --other-thing (default) │\n"
          "│ --realtime, --no-realtime                 │\n"
          "╰───────────────────────────────────────────╯")
  assert parse_errors.flag_names_in_help(text) == ["--seconds", "--realtime", "--no-realtime"]
