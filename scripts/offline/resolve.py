"""Resolve what the offline kit carries: the dependency closure of the training requirements for the host's
Python and platform, less what the host has.

  python scripts/offline/resolve.py [--python 3.12] [--max-glibc 2.34] [--out DIR] [--host FILE]

Reads train_requirements.in (what training imports), requirements.txt (their versions) and
host_packages.txt (what the host has, with versions where known); runs pip's resolver in a dry run
(nothing is installed; needs PyPI) with every host distribution of known version replaced by an empty
stand-in wheel of that version (so that torch's CUDA wheels are not resolved); writes

* kit_requirements.txt: NAME==VERSION of every distribution the kit carries (build_kit.sh downloads
  exactly these, one wheel each, no dependencies);
* kit_host_side.txt: NAME==VERSION of the distributions in the closure that the host provides, as the
  resolution assumed them (rehearse.sh installs these to stand in for the host).

Only PyPI is asked (pip's configuration files are not read), so the result does not depend on local mirrors.
The committed pair in scripts/offline/ is for the host (Python 3.12); the closure differs between Pythons
(e.g. Deprecated 3.x needs 3.12), so rehearse.sh resolves its own for this machine's Python into --out,
with a --host list that stands for its virtualenv (host_packages.txt's names, torch as installed there).
"""

from __future__ import annotations

import argparse
import base64
import hashlib
import json
import os
import re
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent.parent


def normalize(name: str) -> str:
  return re.sub(r"[-_.]+", "-", name).lower()


def read_lines(path: Path) -> list[str]:
  return [ln.split("#", 1)[0].strip() for ln in path.read_text().splitlines() if ln.split("#", 1)[0].strip()]


def parse_pins(lines: list[str]) -> dict[str, tuple[str, str | None]]:
  """{normalized name: (name, version or None)} of ``NAME`` / ``NAME==VERSION`` lines (others: version None)."""
  out = {}
  for ln in lines:
    m = re.match(r"^([A-Za-z0-9][A-Za-z0-9._-]*)\s*(?:==\s*([^\s;,]+))?", ln)
    if m:
      out[normalize(m.group(1))] = (m.group(1), m.group(2))
  return out


def platforms(max_glibc: tuple[int, int]) -> list[str]:
  """manylinux tags of x86-64, newest first, up to ``max_glibc``."""
  tags = [f"manylinux_2_{n}_x86_64" for n in range(max_glibc[1], 4, -1)] if max_glibc[0] == 2 else []
  return tags + ["manylinux2014_x86_64", "manylinux2010_x86_64", "manylinux1_x86_64"]


def stub_wheel(folder: Path, name: str, version: str) -> Path:
  """An empty wheel ``name==version+host`` (no files, no requirements): the host's copy, for the resolver."""
  dist = re.sub(r"[-_.]+", "_", name)
  v = f"{version}+host"
  path = folder / f"{dist}-{v}-py3-none-any.whl"
  di = f"{dist}-{v}.dist-info"
  files = {f"{di}/METADATA": f"Metadata-Version: 2.1\nName: {name}\nVersion: {v}\n",
           f"{di}/WHEEL": "Wheel-Version: 1.0\nGenerator: omnistair-resolve\nRoot-Is-Purelib: true\n"
                          "Tag: py3-none-any\n"}
  with zipfile.ZipFile(path, "w") as z:
    record = []
    for k, text in files.items():
      data = text.encode()
      z.writestr(k, data)
      digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
      record.append(f"{k},sha256={digest},{len(data)}")
    z.writestr(f"{di}/RECORD", "\n".join(record + [f"{di}/RECORD,,"]) + "\n")
  return path


def resolve(python: str, max_glibc: tuple[int, int], host_file: Path = HERE / "host_packages.txt"
            ) -> tuple[list[tuple[str, str]], list[tuple[str, str]], list[str]]:
  """(kit, host side, notes): NAME==VERSION pairs sorted by name."""
  wanted = read_lines(HERE / "train_requirements.in")
  pins = parse_pins(read_lines(REPO / "requirements.txt"))
  host = parse_pins(read_lines(host_file))
  notes = []
  top = []
  for name in wanted:
    n = normalize(name)
    if n in host:
      v = host[n][1]
      top.append(f"{name}=={v}" if v else name)
      if v and n in pins and pins[n][1] and pins[n][1] != v:
        notes.append(f"{name}: the host has {v}, requirements.txt pins {pins[n][1]}; the host's is used")
    elif n in pins and pins[n][1]:
      top.append(f"{name}=={pins[n][1]}")
    else:
      raise SystemExit(f"resolve.py: error: {name} has no NAME==VERSION pin in requirements.txt")
  abi = "cp" + python.replace(".", "")
  with tempfile.TemporaryDirectory() as tmp:
    tmp = Path(tmp)
    stubs = tmp / "stubs"
    stubs.mkdir()
    constraints = []
    for n, (name, v) in sorted(host.items()):
      if v:
        stub_wheel(stubs, name, v)
        constraints.append(f"{name}=={v}")
    (tmp / "top.txt").write_text("\n".join(top) + "\n")
    (tmp / "constraints.txt").write_text("\n".join(constraints) + "\n")
    cmd = [sys.executable, "-m", "pip", "install", "--dry-run", "--ignore-installed", "--quiet",
           "--report", str(tmp / "report.json"), "--only-binary=:all:", "--python-version", python,
           "--implementation", "cp", "--abi", abi, "--abi", "abi3", "--abi", "none",
           *[a for p in platforms(max_glibc) for a in ("--platform", p)],
           "--target", str(tmp / "target"), "--find-links", str(stubs),
           "-r", str(tmp / "top.txt"), "-c", str(tmp / "constraints.txt")]
    env = {**os.environ, "PIP_CONFIG_FILE": os.devnull, "PIP_DISABLE_PIP_VERSION_CHECK": "1"}
    for k in ("PIP_FIND_LINKS", "PIP_EXTRA_INDEX_URL", "PIP_INDEX_URL", "PIP_CONSTRAINT"):
      env.pop(k, None)
    subprocess.run(cmd, check=True, env=env)
    report = json.loads((tmp / "report.json").read_text())
  kit, side = [], []
  for item in report["install"]:
    name, version = item["metadata"]["name"], item["metadata"]["version"]
    if normalize(name) in host:
      side.append((normalize(name), version.split("+host")[0]))
    else:
      kit.append((normalize(name), version))
  return sorted(kit), sorted(side), notes


def main() -> int:
  ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  ap.add_argument("--python", default="3.12", help="the host's Python (major.minor)")
  ap.add_argument("--max-glibc", default="2.34", help="newest manylinux glibc the host runs")
  ap.add_argument("--out", type=Path, default=HERE, help="folder for the two files")
  ap.add_argument("--host", type=Path, default=HERE / "host_packages.txt", help="what the host has")
  a = ap.parse_args()
  glibc = tuple(int(x) for x in a.max_glibc.split("."))
  kit, side, notes = resolve(a.python, glibc, a.host)
  a.out.mkdir(parents=True, exist_ok=True)
  host_arg = "" if a.host == HERE / "host_packages.txt" else f" --host {a.host}"
  head = (f"# Generated by `python scripts/offline/resolve.py --python {a.python} --max-glibc {a.max_glibc}"
          f"{host_arg}` (pip's resolver on PyPI)\n# from train_requirements.in, requirements.txt and "
          f"{a.host.name}; do not edit.\n")
  notes_txt = "".join(f"# note: {x}\n" for x in notes)
  (a.out / "kit_requirements.txt").write_text(
    head + f"# What the kit carries for Python {a.python}: the closure less what the host has "
           f"({len(kit)} distributions).\n" + notes_txt + "".join(f"{n}=={v}\n" for n, v in kit))
  (a.out / "kit_host_side.txt").write_text(
    head + f"# What the closure takes from the host, at the versions the resolution assumed "
           f"({len(side)} distributions;\n# rehearse.sh installs these, torch and torchvision excepted, "
           f"to stand in for the host).\n" + "".join(f"{n}=={v}\n" for n, v in side))
  print(f"resolve.py: {len(kit)} distributions for the kit, {len(side)} from the host", file=sys.stderr)
  for x in notes:
    print(f"resolve.py: note: {x}", file=sys.stderr)
  return 0


if __name__ == "__main__":
  sys.exit(main())
