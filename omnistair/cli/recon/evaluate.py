"""`omnistair recon eval`: Table II metrics of a network beside the raw and Telea references."""

from __future__ import annotations

from omnistair.cli.flags import comma_list
from omnistair.cli.output import dumps
from omnistair.errors import UsageError


def evaluate(data: str, checkpoint: str | None = None, onnx: str | None = None, split: str = "test,heldout",
             max_frames: int | None = None, figures: str | None = None, guardrails: bool = False,
             json: bool = False) -> int:
  """Table II metrics of a network and of the raw and Telea-inpainting references on the same frames.

  Args:
    data: dataset directory.
    checkpoint: a torch checkpoint (last.pt, or last.pt#ema for its weight average); default: the
      shipped ONNX model.
    onnx: an ONNX file instead of a checkpoint.
    split: comma-separated splits to evaluate (test, heldout, val, train).
    max_frames: evaluate only the first N frames of each split.
    figures: write raw / reconstructed / ground truth / error figures per family to this directory.
    guardrails: run the ONNX model inside the onboard guardrails (outlier cells rejected, output bounded
      at measured cells, the raw map below 1 % coverage; docs/guardrails.md), as `ReconRunner.reconstruct`
      does on the robot; off: the bare network. Needs an ONNX model.
    json: print JSON instead of Markdown.
  """
  from omnistair.recon.evaluate import checkpoint_predictor, evaluate as run_eval, onnx_predictor, save_figures

  if checkpoint and onnx:
    raise UsageError("give --checkpoint or --onnx, not both")
  if checkpoint and guardrails:
    raise UsageError("--guardrails runs an ONNX model as on the robot; give --onnx (or neither), not --checkpoint")
  pred, info = checkpoint_predictor(checkpoint) if checkpoint else onnx_predictor(onnx, guardrails=guardrails)
  name = info.get("model") or "network"
  res = run_eval(pred, data, comma_list(split), name=name, max_frames=max_frames)
  if figures:
    info["figures"] = save_figures(pred, data, figures)
  if json:
    print(dumps({"model": info, "results": res}, indent=1))
  else:
    print(f"model: {info}")
    for s, entry in res.items():
      print_split(s, entry, name)
  return 0


def print_split(split: str, entry: dict, name: str) -> None:
  """The Markdown tables of one split's results: Table II, per family and coverage group, the edge
  classes and the regions."""
  from omnistair.recon.evaluate import edge_markdown, markdown_table, region_markdown

  print()
  print(markdown_table(entry["rows"], title=f"{split} split, {entry['frames']} frames"))
  if entry.get("guardrails"):
    print("guardrails: " + ", ".join(f"{k} {v}" for k, v in entry["guardrails"].items()))
  for key, what in (("families", "per family"), ("coverage", "per input coverage (fraction of valid cells)")):
    if entry.get(key):
      group_rows = {f"{g} ({d['frames']})": d["rows"][name] for g, d in entry[key].items()}
      print()
      print(markdown_table(group_rows, title=f"{split}: {name} {what}", coverage=False))
  if entry.get("edges"):
    print()
    print(edge_markdown(entry["edges"], title=f"{split}: {name} E-MAE per edge class (seen from the robot; "
                                              "raw: the input map on its measured cells)"))
  if entry.get("regions"):
    print()
    print(region_markdown(entry["regions"], title=f"{split}: {name} G-MSE per region (parts sum to G-MSE; "
                                                  "raw: the input map on its measured cells)"))
