"""The package's layers hold: every import in ``omnistair/`` (module level or inside a function) runs down a
layer or stays inside its own package, no import cycle joins two modules, and the heavy dependencies stay in
the layers that may have them.

The graph is read from the source (``ast``), so an import inside a function counts as much as one at the top.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "omnistair"

# Lowest first. A module may import its own unit and any unit of a lower rank; units of one rank are
# siblings and do not import each other.
LAYERS: tuple[tuple[str, ...], ...] = (
  ("omnistair", "omnistair.errors", "omnistair.strict_json", "omnistair.machine"),
  ("omnistair.grid", "omnistair.committed_policy"),
  ("omnistair.perception",),
  ("omnistair.io", "omnistair.deploy"),
  ("omnistair.dds",),
  ("omnistair.terrain",),
  ("omnistair.viz",),
  ("omnistair.sim",),
  ("omnistair.replay",),
  ("omnistair.recon",),
  ("omnistair.tasks",),
  ("omnistair.cli",),
)

# Third-party packages a unit below a given rank may not import (the robot side runs without them).
HEAVY = {
  "mjlab": "omnistair.tasks", "warp": "omnistair.tasks", "torch": "omnistair.recon",
  "mujoco": "omnistair.sim", "mujoco_lidar": "omnistair.sim", "cyclonedds": "omnistair.dds",
}
MJLAB_ONLY_IN = "omnistair.tasks"  # the only layer importing mjlab, the CLI included


def module_name(path: Path) -> str:
  """``omnistair/a/b.py`` -> ``omnistair.a.b``; a package's ``__init__.py`` -> the package."""
  parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
  return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path, known: frozenset[str] = frozenset()) -> list[tuple[str, int]]:
  """Every module ``path`` imports, absolute, with its line. ``from X import y`` yields ``X.y`` where that is a
  module of ``known`` (a submodule), else ``X``."""
  name = module_name(path)
  package = name if path.name == "__init__.py" else name.rpartition(".")[0]
  out = []
  for node in ast.walk(ast.parse(path.read_text(), str(path))):
    if isinstance(node, ast.Import):
      out += [(a.name, node.lineno) for a in node.names]
    elif isinstance(node, ast.ImportFrom):
      if node.level:
        base = package.split(".")[: len(package.split(".")) - node.level + 1]
        mod = ".".join(base + ([node.module] if node.module else []))
      else:
        mod = node.module or ""
      subs = [f"{mod}.{a.name}" for a in node.names if f"{mod}.{a.name}" in known]
      out += [(m, node.lineno) for m in subs]
      if len(subs) < len(node.names):
        out.append((mod, node.lineno))
  return out


def unit_of(module: str) -> tuple[int, str] | None:
  """(rank, unit) of an omnistair module: the longest unit of LAYERS that is it or contains it."""
  best = None
  for rank, units in enumerate(LAYERS):
    for unit in units:
      if (module == unit or module.startswith(unit + ".")) and (best is None or len(unit) > len(best[1])):
        best = (rank, unit)
  return best


def modules() -> dict[str, Path]:
  return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def internal_graph() -> dict[str, dict[str, int]]:
  """module -> {imported omnistair module: line}, only imports of modules that exist."""
  mods = modules()
  graph = {}
  for name, path in mods.items():
    graph[name] = {}
    for target, line in imports_of(path, frozenset(mods)):
      if target in mods and target != name:
        graph[name].setdefault(target, line)
  return graph


def test_unit_table_covers_every_module():
  assert [m for m in modules() if unit_of(m) is None] == []


def test_no_import_runs_up_a_layer_or_across_siblings():
  bad = []
  for src, targets in internal_graph().items():
    rank_s, unit_s = unit_of(src)
    for dst, line in targets.items():
      rank_d, unit_d = unit_of(dst)
      if unit_d == unit_s or dst == "omnistair":
        continue
      if rank_d >= rank_s:
        bad.append(f"{src}:{line} imports {dst} ({'a sibling' if rank_d == rank_s else 'a higher layer'})")
  assert bad == []


def test_no_import_cycle():
  graph = internal_graph()
  state: dict[str, int] = {}  # 1: on the stack, 2: done
  cycles = []

  def visit(node: str, stack: list[str]) -> None:
    state[node] = 1
    stack.append(node)
    for nxt in graph[node]:
      if state.get(nxt) == 1:
        cycles.append(" -> ".join(stack[stack.index(nxt):] + [nxt]))
      elif nxt not in state:
        visit(nxt, stack)
    stack.pop()
    state[node] = 2

  for node in graph:
    if node not in state:
      visit(node, [])
  assert cycles == []


@pytest.mark.parametrize("package", sorted(HEAVY))
def test_heavy_dependencies_stay_up(package):
  lowest = unit_of(HEAVY[package])[0]
  bad = []
  for name, path in modules().items():
    rank, unit = unit_of(name)
    for target, line in imports_of(path):
      if target.split(".")[0] != package:
        continue
      if rank < lowest or (package == "mjlab" and unit != MJLAB_ONLY_IN):
        bad.append(f"{name}:{line} imports {target}")
  assert bad == []


def test_the_checks_see_an_import_inside_a_function(tmp_path):
  """The reader finds a function-level, a relative and a from-import, so a buried upward import cannot hide."""
  pkg = tmp_path / "omnistair" / "io"
  pkg.mkdir(parents=True)
  f = pkg / "x.py"
  f.write_text("def f():\n  from ..sim import scene\n  import omnistair.replay\n  from . import livox\n")
  global PACKAGE
  saved, PACKAGE = PACKAGE, tmp_path / "omnistair"
  try:
    got = {t for t, _ in imports_of(f, frozenset({"omnistair.sim.scene", "omnistair.io.livox"}))}
  finally:
    PACKAGE = saved
  assert got == {"omnistair.sim.scene", "omnistair.replay", "omnistair.io.livox"}
  assert unit_of("omnistair.sim.scene")[0] > unit_of("omnistair.io.x")[0]
