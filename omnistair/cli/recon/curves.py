"""`omnistair recon curves`: validation curves of training runs side by side."""

from __future__ import annotations

from omnistair.cli.output import dumps
from omnistair.cli.recon.common import labelled, values_are_user_errors


def curves(checkpoints: str, labels: str | None = None, every: int = 1000, json: bool = False) -> int:
  """Validation curves of training runs side by side (the scores ``recon train`` keeps in each
  checkpoint), each run against the first at the same step: does a lead grow or shrink with training?

  Args:
    checkpoints: comma-separated checkpoints (last.pt); ``RUN/last.pt#ema`` for the weight average's
      scores. The first is the reference.
    labels: comma-separated names of the runs (default: the paths).
    every: show the steps that are multiples of this (and each run's last step).
    json: print JSON ({label: {step: {metric: value in m or m^2}}}) instead of Markdown.
  """
  from omnistair.recon.curves import curves_markdown, validation_curve

  with values_are_user_errors():
    got = {n: validation_curve(p) for n, p in labelled(checkpoints, labels, 1, "checkpoints").items()}
    text = dumps(got, indent=1) if json else curves_markdown(got, every)
  print(text)
  return 0
