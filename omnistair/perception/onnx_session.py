"""The onnxruntime session of an onboard ONNX file (the EGAU reconstruction, the policy), set up one way.

Sequential execution, one inter-op thread, ``num_threads`` intra-op threads (0: onnxruntime's default,
all cores), warnings off; a file onnxruntime cannot load is the caller's error class naming the file.
"""

from __future__ import annotations

from pathlib import Path


def default_providers() -> list[str]:
  """CUDA when onnxruntime offers it, then the CPU."""
  import onnxruntime as ort

  avail = ort.get_available_providers()
  return [p for p in ("CUDAExecutionProvider", "CPUExecutionProvider") if p in avail]


def onnx_session(path: Path, num_threads: int, providers: list[str], error: type[Exception],
                 profile_prefix: str | None = None):
  """An ``onnxruntime.InferenceSession`` of ``path`` on ``providers``; ``error`` (one line naming the file)
  when the file is corrupt or unreadable. ``profile_prefix``: onnxruntime's per-node profile to that prefix."""
  import onnxruntime as ort

  so = ort.SessionOptions()
  so.intra_op_num_threads = int(num_threads)
  so.inter_op_num_threads = 1
  so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
  so.log_severity_level = 3
  if profile_prefix is not None:
    so.enable_profiling = True
    so.profile_file_prefix = profile_prefix
  try:
    return ort.InferenceSession(str(path), so, providers=providers)
  except Exception as e:  # onnxruntime raises its own InvalidProtobuf / Fail types
    raise error(f"{path}: corrupt or unreadable ONNX file ({type(e).__name__}: {str(e)[:200]})") from e
