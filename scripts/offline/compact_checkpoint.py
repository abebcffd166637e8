"""A training checkpoint small enough to come back from the GPU host and to commit (at most 16 MiB).

A stair-task checkpoint is 21.2 MB: 1.76 M float32 parameters (7.0 MB) and Adam's two float32 moments
of each (14.1 MB; ``python -m omnistair.tasks.checkpoint``). This keeps the parameters, normalizers,
iteration, learning rate and ``infos`` (terrain levels, step counter) exactly and stores the moments
in bfloat16 (float32's range, 8 significant bits: relative error at most 2^-8), 14.1 MB in all. Adam's
update divides one moment by the square root of the other, so it changes by well under 1 % when
resumed; torch's ``Optimizer.load_state_dict`` casts the moments back to float32. If even that is
over ``--max-bytes``, the moments are left out (Adam starts afresh, at the saved learning rate).

  python scripts/offline/compact_checkpoint.py IN OUT [--max-bytes N]     # prints JSON
"""

from __future__ import annotations

import argparse
import io
import json
import sys
from pathlib import Path

import torch

MAX_BYTES = 16 << 20
MOMENTS = ("exp_avg", "exp_avg_sq")


def _bytes(obj) -> bytes:
  buf = io.BytesIO()
  torch.save(obj, buf)
  return buf.getvalue()


def compact(src: Path, dst: Path, max_bytes: int = MAX_BYTES) -> dict:
  """Write the compact form of checkpoint ``src`` to ``dst``; {bytes, source_bytes, moments}."""
  ckpt = torch.load(src, map_location="cpu", weights_only=False)
  opt = ckpt["optimizer_state_dict"]
  for state in opt["state"].values():
    for k in MOMENTS:
      if k in state and state[k].is_floating_point():
        state[k] = state[k].to(torch.bfloat16)
  data, moments = _bytes(ckpt), "bfloat16"
  if len(data) > max_bytes:
    ckpt["optimizer_state_dict"] = {"state": {}, "param_groups": opt["param_groups"]}
    data, moments = _bytes(ckpt), "dropped"
  if len(data) > max_bytes:
    raise SystemExit(f"compact_checkpoint.py: error: {src}: {len(data)} bytes even without Adam's moments, "
                     f"over {max_bytes}")
  dst.parent.mkdir(parents=True, exist_ok=True)
  dst.write_bytes(data)
  return {"file": str(dst), "bytes": len(data), "source_bytes": Path(src).stat().st_size, "moments": moments,
          "iter": ckpt.get("iter")}


def main() -> int:
  ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  ap.add_argument("src", type=Path)
  ap.add_argument("dst", type=Path)
  ap.add_argument("--max-bytes", type=int, default=MAX_BYTES)
  a = ap.parse_args()
  if not a.src.is_file():
    print(f"compact_checkpoint.py: error: {a.src}: no such checkpoint", file=sys.stderr)
    return 2
  print(json.dumps(compact(a.src, a.dst, a.max_bytes)))
  return 0


if __name__ == "__main__":
  sys.exit(main())
