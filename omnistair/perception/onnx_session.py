"""The onnxruntime session of an onboard ONNX file (the EGAU reconstruction, the policy), set up one way.

Sequential execution, one inter-op thread, ``num_threads`` intra-op threads (0: onnxruntime's default,
all cores), warnings off; a file onnxruntime cannot load is the caller's error class naming the file.

Providers (``--providers tensorrt,cuda,cpu`` of the onboard commands, :func:`parse_providers`): the session
runs on the first one this onnxruntime build offers, the later ones available behind it (onnxruntime's
per-node fallback). When a requested one is skipped, ONE line on stderr says which runs and why
(:func:`select_providers`); none of them available is a :class:`ProviderError`. TensorRT caches its engines
(``trt_engine_cache_enable``) in ``$OMNISTAIR_TRT_CACHE`` (default ``~/.cache/omnistair/tensorrt``).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from omnistair.errors import UsageError, UserError

PROVIDER_NAMES = {"tensorrt": "TensorrtExecutionProvider", "cuda": "CUDAExecutionProvider",
                  "cpu": "CPUExecutionProvider"}
"""The ``--providers`` names and onnxruntime's execution providers they stand for."""
_SHORT = {v: k.upper() if k != "tensorrt" else "TensorRT" for k, v in PROVIDER_NAMES.items()}
_reported: set[str] = set()  # the fallback lines printed (the policy's and the EGAU's sessions say it once)


class ProviderError(UserError):
  """None of the requested execution providers is available in this onnxruntime build."""


def parse_providers(text: str, flag: str = "--providers") -> tuple[str, ...]:
  """onnxruntime's provider names of a ``--providers`` value ("tensorrt,cuda,cpu"); a :class:`UsageError`
  (one line, exit 2) for an empty value or an unknown name."""
  names = [x.strip().lower() for x in str(text).split(",") if x.strip()]
  if not names:
    raise UsageError(f"{flag} needs at least one of {', '.join(PROVIDER_NAMES)}")
  bad = [n for n in names if n not in PROVIDER_NAMES]
  if bad:
    raise UsageError(f"{flag}: unknown provider {bad[0]!r} (known: {', '.join(PROVIDER_NAMES)})")
  return tuple(dict.fromkeys(PROVIDER_NAMES[n] for n in names))


def default_providers() -> list[str]:
  """CUDA when onnxruntime offers it, then the CPU."""
  import onnxruntime as ort

  avail = ort.get_available_providers()
  return [p for p in ("CUDAExecutionProvider", "CPUExecutionProvider") if p in avail]


def trt_cache_dir() -> Path:
  """Where TensorRT's engines are cached: ``$OMNISTAIR_TRT_CACHE``, default ``~/.cache/omnistair/tensorrt``."""
  return Path(os.environ.get("OMNISTAIR_TRT_CACHE") or Path.home() / ".cache" / "omnistair" / "tensorrt")


def _short(p: str) -> str:
  return _SHORT.get(p, p.removesuffix("ExecutionProvider"))


def select_providers(wanted, available=None) -> tuple[list[str], str | None]:
  """The requested providers this onnxruntime offers, in the requested order, and the one line saying which
  runs and why a requested one did not (None when the first requested one runs); :class:`ProviderError`
  when none is available. ``available``: default ``onnxruntime.get_available_providers()``."""
  if available is None:
    import onnxruntime as ort

    available = ort.get_available_providers()
  wanted = list(dict.fromkeys(wanted))
  chosen = [p for p in wanted if p in available]
  avail = ", ".join(_short(p) for p in available) or "none"
  missing = [p for p in wanted if p not in available]
  if not chosen:
    raise ProviderError(f"onnxruntime: {', '.join(missing)} not available in this build (available: {avail})")
  note = None
  if wanted[0] != chosen[0]:
    skipped = [p for p in wanted[:wanted.index(chosen[0])]]
    note = (f"onnxruntime: {', '.join(skipped)} not available in this build (available: {avail}); "
            f"running {chosen[0]}")
  return chosen, note


def _report(note: str) -> None:
  if note not in _reported:
    _reported.add(note)
    print(note, file=sys.stderr)


def onnx_session(path: Path, num_threads: int, providers: list[str], error: type[Exception],
                 profile_prefix: str | None = None):
  """An ``onnxruntime.InferenceSession`` of ``path`` on the first of ``providers`` onnxruntime offers (see
  :func:`select_providers`); ``error`` (one line naming the file) when the file is corrupt or unreadable.
  ``profile_prefix``: onnxruntime's per-node profile to that prefix."""
  import onnxruntime as ort

  chosen, note = select_providers(providers)
  so = ort.SessionOptions()
  so.intra_op_num_threads = int(num_threads)
  so.inter_op_num_threads = 1
  so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
  so.log_severity_level = 3
  if profile_prefix is not None:
    so.enable_profiling = True
    so.profile_file_prefix = profile_prefix
  plist: list = list(chosen)
  if "TensorrtExecutionProvider" in chosen:
    cache = trt_cache_dir()
    cache.mkdir(parents=True, exist_ok=True)
    i = chosen.index("TensorrtExecutionProvider")
    plist[i] = ("TensorrtExecutionProvider", {"trt_engine_cache_enable": "True", "trt_engine_cache_path": str(cache)})
  try:
    session = ort.InferenceSession(str(path), so, providers=plist)
  except Exception as e:  # onnxruntime raises its own InvalidProtobuf / Fail types
    raise error(f"{path}: corrupt or unreadable ONNX file ({type(e).__name__}: {str(e)[:200]})") from e
  ran = session.get_providers()[0] if session.get_providers() else None
  if ran is not None and ran != chosen[0]:  # offered by the build, but it failed to start (e.g. no CUDA library)
    note = f"onnxruntime: {chosen[0]} failed to start (no usable device or library); running {ran}"
  if note is not None:
    _report(note)
  return session
