"""Validation curves of training runs side by side: does one model's lead grow or shrink with training?

``recon train`` scores the network (and its weight average) on the validation frames every
``eval_every`` steps and keeps the scores in the checkpoint (``history``). These functions read them
back and lay several runs out on common steps, each against the first run at the same step.
"""

from __future__ import annotations

from omnistair.perception.metrics import TABLE2_SCALE, TABLE2_TITLES
from omnistair.recon.checkpoint import EMA_SUFFIX, CheckpointError, read_checkpoint

CURVE_METRICS = tuple(TABLE2_SCALE)


def validation_curve(path: str) -> dict[int, dict[str, float]]:
  """{step: {metric: value (m, m^2)}} of a run's validation history; ``RUN/last.pt#ema`` gives the
  weight average's scores, a plain path the trained weights'."""
  ck, use_ema = read_checkpoint(path)
  history = ck.get("history")
  if not history:
    raise CheckpointError(f"{path}: holds no validation history (trained with --eval-every beyond --steps?)")
  curve = {}
  for h in history:
    m = h.get("ema") if use_ema else h
    if m is None:
      raise CheckpointError(f"{path}: step {h['step']} has no weight-average scores; drop {EMA_SUFFIX}")
    curve[int(h["step"])] = {k: float(m[k]) for k in CURVE_METRICS}
  return curve


def curve_rows(curves: dict[str, dict[int, dict[str, float]]], every: int) -> list[int]:
  """The steps to show: multiples of ``every`` that some run scored, and each run's last step."""
  if every < 1:
    raise ValueError(f"every must be >= 1, got {every}")
  steps = {s for c in curves.values() for s in c if s % every == 0} | {max(c) for c in curves.values() if c}
  return sorted(steps)


def curves_markdown(curves: dict[str, dict[int, dict[str, float]]], every: int,
                    metrics: tuple[str, ...] = CURVE_METRICS) -> str:
  """One table per metric (Table II units): a row per step, a column per run, each run after the first
  with its change against the first at that step; '-' where a run has no score at that step."""
  names, steps = list(curves), curve_rows(curves, every)
  ref = curves[names[0]]
  out = []
  for k in metrics:
    out += [f"**{TABLE2_TITLES[k]}**", "", "| step | " + " | ".join(names) + " |",
            "|" + "---|" * (len(names) + 1)]
    for s in steps:
      cells = []
      for n in names:
        v = curves[n].get(s)
        if v is None:
          cells.append("-")
          continue
        cell = f"{v[k] / TABLE2_SCALE[k]:.2f}"
        if n != names[0] and s in ref and ref[s][k]:
          cell += f" ({100 * (v[k] / ref[s][k] - 1):+.1f} %)"
        cells.append(cell)
      out.append(f"| {s} | " + " | ".join(cells) + " |")
    out.append("")
  out.append(f"Validation frames of each run (its --val-frames); changes against {names[0]} at the same step.")
  return "\n".join(out)
