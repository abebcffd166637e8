"""Layer checks shared by the runtime import tests: import modules with some packages made unimportable."""

import subprocess
import sys


def assert_imports_without(blocked: tuple[str, ...], modules: tuple[str, ...], optional: tuple[str, ...] = ()) -> None:
  """In a fresh interpreter where every ``blocked`` package raises ImportError, ``modules`` import (and so
  do the ``optional`` ones that are installed)."""
  code = (
    "import importlib, importlib.util, sys\n"
    f"for name in {blocked!r}:\n"
    "  sys.modules[name] = None  # any import of these now raises ImportError\n"
    f"for m in {modules!r}:\n"
    "  importlib.import_module(m)\n"
    f"for m in {optional!r}:\n"
    "  if importlib.util.find_spec(m):\n"
    "    importlib.import_module(m)\n"
    "print('ok')\n"
  )
  r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
  assert r.returncode == 0, r.stderr
  assert r.stdout.strip() == "ok"
