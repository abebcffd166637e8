"""The machine a figure came from: CPU model, vector ISA, threads and library versions.

Every `omnistair bench ...` JSON carries ``machine_info()`` under the key ``"machine"`` so that a
timing can always be traced to the CPU (and its AVX-512 support) that produced it. Standard
library only: versions are read from the installed distributions, nothing is imported.
"""

from __future__ import annotations

import os
import platform
from importlib import metadata

LIBRARIES = ("numpy", "numba", "onnxruntime", "torch", "mujoco", "mujoco-warp", "mjlab", "rsl-rl-lib")
"""Distributions whose versions a benchmark records (None when not installed)."""

VECTOR_FLAGS = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512bw", "avx512vl", "avx512_vnni", "avx_vnni",
                "amx_tile")
"""/proc/cpuinfo flags that decide which kernels numpy, onnxruntime and torch pick."""


def cpu_flags(cpuinfo: str) -> set[str]:
  """The ``flags`` of the first processor in a /proc/cpuinfo text (empty set when there is none)."""
  for line in cpuinfo.splitlines():
    key, _, value = line.partition(":")
    if key.strip() in ("flags", "Features"):
      return set(value.split())
  return set()


def cpu_model(cpuinfo: str) -> str:
  """The ``model name`` of the first processor in a /proc/cpuinfo text, or platform's guess."""
  for line in cpuinfo.splitlines():
    key, _, value = line.partition(":")
    if key.strip() == "model name" and value.strip():
      return value.strip()
  return platform.processor() or platform.machine() or "unknown"


def vector_isa(flags: set[str]) -> str:
  """The widest x86 vector extension in ``flags``: 'avx512', 'avx2', 'avx', 'sse' or 'none'."""
  if "avx512f" in flags:
    return "avx512"
  for name in ("avx2", "avx"):
    if name in flags:
      return name
  return "sse" if any(f.startswith("sse") for f in flags) else "none"


def library_versions(names: tuple[str, ...] = LIBRARIES) -> dict[str, str | None]:
  """Installed version of each distribution (None when absent)."""
  out: dict[str, str | None] = {}
  for name in names:
    try:
      out[name] = metadata.version(name)
    except metadata.PackageNotFoundError:
      out[name] = None
  return out


def _read_cpuinfo() -> str:
  try:
    with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
      return f.read()
  except OSError:
    return ""


def machine_info(threads: int | None = None) -> dict:
  """What a benchmark ran on: CPU model, vector ISA and flags, cores, threads used, versions."""
  text = _read_cpuinfo()
  flags = cpu_flags(text)
  return {
    "cpu_model": cpu_model(text),
    "arch": platform.machine(),
    "vector_isa": vector_isa(flags),
    "avx512": "avx512f" in flags,
    "vector_flags": [f for f in VECTOR_FLAGS if f in flags],
    "logical_cores": os.cpu_count(),
    "threads": threads,
    "python": platform.python_version(),
    "libraries": library_versions(),
  }


def machine_label(info: dict) -> str:
  """One line naming the machine of a figure, e.g. 'AMD EPYC (avx2, 2 cores, 1 thread)'."""
  threads = info.get("threads")
  t = "" if threads is None else f", {threads} thread{'s' if threads != 1 else ''}"
  return f"{info['cpu_model']} ({info['vector_isa']}, {info['logical_cores']} cores{t})"
