"""`omnistair` command line: `omnistair GROUP [COMMAND] [--flags]`.

Each command is a plain function whose signature tyro turns into flags; modules are imported
only when their command runs, so `omnistair bench mapping` never imports torch or mjlab.

The contract every command keeps (see :func:`run`): ``--json`` prints one strict JSON document on
stdout and everything else goes to stderr (omnistair.cli.output); a user error is one line,
``omnistair <command>: error: <message>``, on stderr with exit code 2 and no traceback
(``--debug`` or ``OMNISTAIR_DEBUG=1`` shows it); exit code 1 is for internal failures only.
"""

from __future__ import annotations

import importlib
import os
import sys
import traceback
import warnings

COMMANDS: dict[str, tuple[str, str]] = {
  "demo": ("omnistair.cli.demo:main", "the main job: stair course, Mid-360, rolling map, figures"),
  "eval mapping": ("omnistair.cli.eval_mapping:main", "rolling map vs probabilistic baseline per direction"),
  "record": ("omnistair.cli.replay:record", "write a simulated run as a ROS 2 bag (PointCloud2 + Odometry)"),
  "replay": ("omnistair.cli.replay:main", "replay a ROS 1 or ROS 2 bag through the rolling map and EGAU"),
  "play": ("omnistair.cli.play:play", "publish a bag's clouds and odometry on DDS (ROS 2 topics), paced by its clock"),
  "convert": ("omnistair.cli.convert:convert", "point files (.npy, .pcd, .ply) with poses -> ROS 2 bag"),
  "bench lidar": ("omnistair.cli.bench:lidar", "Mid-360 simulation throughput per frame"),
  "bench mapping": ("omnistair.cli.bench:mapping", "fusion and extraction time, rolling map vs baseline"),
  "bench soak": ("omnistair.cli.bench:soak", "long run in simulated time: memory and latency drift"),
  "bench decode": ("omnistair.cli.bench_io:decode", "Livox CustomMsg / PointCloud2 bytes -> points, one thread"),
  "bench recon": ("omnistair.cli.recon.bench:bench", "EGAU ONNX latency at batch 1"),
  "bench loco": ("omnistair.cli.loco:bench", "env-steps/s of the stair task vs mjlab's stock task"),
  "data generate": ("omnistair.cli.data:generate", "EGAU training data from the real pipeline"),
  "recon train": ("omnistair.cli.recon.train:train", "train EGAU or the baseline"),
  "recon eval": ("omnistair.cli.recon.evaluate:evaluate", "Table II metrics of a checkpoint and references"),
  "recon export": ("omnistair.cli.recon.export:export", "single-file ONNX export"),
  "recon pad": ("omnistair.cli.recon.pad:pad", "pad an ONNX model's channels for onnxruntime's fast x86 kernels"),
  "recon profile": ("omnistair.cli.recon.profile:profile",
                    "per-op and per-resolution time of an ONNX model, one thread"),
  "recon quantize": ("omnistair.cli.recon.quantize:quantize",
                     "int8 copy of an ONNX model, calibrated on training frames"),
  "recon ablation": ("omnistair.cli.recon.ablation:ablation", "the five rows of Table II"),
  "recon compare": ("omnistair.cli.recon.compare:compare", "paired terrain bootstrap of models' Table II metrics"),
  "recon curves": ("omnistair.cli.recon.curves:curves", "validation curves of training runs side by side"),
  "loco train": ("omnistair.cli.loco:train", "PPO training of a stair task"),
  "loco eval": ("omnistair.cli.loco:evaluate", "safe stepping rate and velocity tracking"),
  "loco export": ("omnistair.cli.loco:export", "ONNX export of a policy"),
  "deploy sim": ("omnistair.cli.deploy:sim", "the onboard controller driving the G1 in MuJoCo (sim2sim)"),
  "deploy eval": ("omnistair.cli.deploy:evaluate", "safe stepping rate with perception in the loop"),
  "deploy view": ("omnistair.cli.deploy:view", "a run of deploy sim --record in the browser (robot, map, footholds)"),
  "bench deploy": ("omnistair.cli.deploy:bench", "tick time of extraction + EGAU + policy, one core"),
  "deploy bridge": ("omnistair.cli.deploy_dds:bridge", "a simulated G1 on DDS (rt/lowstate, rt/lowcmd, ROS 2 topics)"),
  "deploy run": ("omnistair.cli.deploy_dds:run", "the onboard controller on DDS: the real G1 or deploy bridge"),
  "map serve": ("omnistair.cli.map_serve:serve", "rolling map + EGAU on DDS: elevation map as GridMap, PointCloud2"),
}


def _usage() -> str:
  lines = ["usage: omnistair [--version] [--debug] COMMAND [--help] [flags]", "", "commands:"]
  for name, (_, doc) in COMMANDS.items():
    lines.append(f"  {name:<16} {doc}")
  lines += ["", "--debug (or OMNISTAIR_DEBUG=1) prints the traceback of an error; exit codes: 0 done,",
            "1 internal failure, 2 user error (bad flag, file or input), 130 interrupted."]
  return "\n".join(lines)


def resolve(argv: list[str]) -> tuple[str, list[str]]:
  """Longest command name matching the start of argv, and the remaining flags."""
  for n in (2, 1):
    name = " ".join(argv[:n])
    if len(argv) >= n and name in COMMANDS:
      return name, argv[n:]
  raise KeyError(" ".join(argv[:2]))


def version() -> str:
  import omnistair

  return omnistair.__version__


def _one_line(e: BaseException) -> str:
  return " ".join(str(e).split()) or type(e).__name__


_OS_USER_ERRORS = (FileNotFoundError, FileExistsError, PermissionError, IsADirectoryError, NotADirectoryError)
"""OSErrors on a named file: a path the user gave (an --out folder, a missing input), not a bug."""


def run(name: str, rest: list[str], debug: bool = False) -> int:
  """Run command ``name`` with flags ``rest`` under the CLI contract; returns the exit code.

  A :class:`omnistair.errors.UserError` (or an OSError naming a file) anywhere in the command prints
  ``omnistair <name>: error: <message>`` on stderr and gives 2, and so does tyro's rejection of the
  flags (omnistair.cli.parse_errors: "--seconds: 'abc' is not a float"); any
  other exception is an internal failure: its traceback, one line, and 1. ``debug`` prints the
  traceback of user errors too. An :class:`omnistair.errors.InputWarning` prints
  ``omnistair <name>: warning: <message>``.
  """
  import tyro

  from omnistair.cli.helptext import for_tyro, print_help
  from omnistair.cli.parse_errors import one_line_parse_errors
  from omnistair.errors import InputWarning, UserError

  prog = f"omnistair {name}"
  module, func = COMMANDS[name][0].split(":")
  show = warnings.showwarning

  def show_warning(message, category, filename, lineno, file=None, line=None):
    if issubclass(category, InputWarning):
      print(f"{prog}: warning: {_one_line(message)}", file=sys.stderr)
    else:
      show(message, category, filename, lineno, file, line)

  with warnings.catch_warnings():
    warnings.simplefilter("always", InputWarning)
    warnings.showwarning = show_warning
    try:
      fn = getattr(importlib.import_module(module), func)
      if "-h" in rest or "--help" in rest:
        return print_help(fn, prog, rest)
      with one_line_parse_errors(fn, prog):  # tyro's box of a bad command line -> a UsageError
        result = tyro.cli(for_tyro(fn), args=rest, prog=prog)
    except SystemExit as e:  # 0 after --help, or a command's sys.exit
      if e.code is None or isinstance(e.code, int):
        return e.code or 0
      print(f"{prog}: error: {e.code}", file=sys.stderr)
      return 2
    except KeyboardInterrupt:
      print(f"{prog}: interrupted", file=sys.stderr)
      return 130
    except UserError as e:
      return _user_error(prog, _one_line(e), debug)
    except _OS_USER_ERRORS as e:
      if e.filename is None:
        return _internal(prog, e)
      return _user_error(prog, f"{e.strerror or type(e).__name__}: {e.filename}", debug)
    except Exception as e:
      return _internal(prog, e)
  return int(result) if isinstance(result, int) and not isinstance(result, bool) else 0


def _user_error(prog: str, message: str, debug: bool) -> int:
  if debug:
    traceback.print_exc()
  print(f"{prog}: error: {message}", file=sys.stderr)
  return 2


def _internal(prog: str, e: BaseException) -> int:
  traceback.print_exc()
  print(f"{prog}: internal error: {type(e).__name__}: {_one_line(e)} (a bug: please report it with the "
        "traceback above)", file=sys.stderr)
  return 1


def main(argv: list[str] | None = None) -> int:
  argv = list(sys.argv[1:] if argv is None else argv)
  debug = os.environ.get("OMNISTAIR_DEBUG", "").lower() in ("1", "true", "yes") or "--debug" in argv
  argv = [a for a in argv if a != "--debug"]
  if not argv or argv[0] in ("-h", "--help"):
    print(_usage())
    return 0
  if argv[0] == "--version":
    print(f"omnistair {version()}")
    return 0
  try:
    name, rest = resolve(argv)
  except KeyError:
    print(f"omnistair: error: unknown command {' '.join(argv[:2])!r}\n\n{_usage()}", file=sys.stderr)
    return 2
  return run(name, rest, debug)


if __name__ == "__main__":
  sys.exit(main())
