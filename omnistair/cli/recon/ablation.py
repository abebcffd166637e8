"""`omnistair recon ablation`: train and score the five rows of Table II."""

from __future__ import annotations

from pathlib import Path

from omnistair.cli.output import dumps
from omnistair.cli.recon.common import values_are_user_errors
from omnistair.errors import UsageError


def report_stem(seeds: tuple[int, ...], rows: tuple[str, ...], support_radius: int | None = None,
                weights: str = "model") -> str:
  """File name (without suffix) of an ablation report, so partial runs never overwrite the full one."""
  from omnistair.recon.ablation import ROW_LABELS

  stem = "ablation"
  if tuple(seeds) != (0,):
    stem += "_seeds" + "-".join(map(str, seeds))
  if tuple(rows) != ROW_LABELS:
    stem += f"_{len(rows)}rows"
  if support_radius is not None:
    stem += f"_sup{support_radius}"
  if weights == "ema":
    stem += "_ema"
  return stem


def ablation(data: str, eval_data: str | None = None, out: str = "runs/ablation", steps: int = 2000,
             batch_size: int = 64, seeds: str = "0", rows: str = "all", max_minutes: float | None = None,
             threads: int = 0, max_eval_frames: int | None = None, support_radius: int | None = None,
             ema_decay: float | None = None, weights: str = "model", resume: bool = True, json: bool = False) -> int:
  """Train and evaluate the rows of Table II; print the table (Markdown + JSON).

  With several seeds each metric is the mean +- sample std over seeds, and the full-vs-baseline
  comparison is given on the means and per seed. Seed 0 runs in OUT/<model>_<terms>, seed S in
  OUT/<model>_<terms>_seed<S>; finished runs there are evaluated, not retrained.

  Args:
    data: training dataset directory, or several comma-separated (train splits concatenated).
    eval_data: dataset whose test and held-out splits are scored (default: the first of data).
    out: directory of the runs and of the report: ablation.json / .md for all rows and seed 0,
      ablation_seeds0-1[_<n>rows].json / .md otherwise.
    steps: optimiser steps per row (same for every row).
    batch_size: frames per step.
    seeds: comma-separated training seeds, e.g. 0,1,2.
    rows: 'all' or comma-separated row labels (Baseline, EGAU, EGAU +Lr, EGAU +Lr+Ls, EGAU +Lr+Ls+Lg).
    max_minutes: wall-time cap per run (runs stopped early report the steps reached).
    threads: torch CPU threads (0: default).
    max_eval_frames: evaluate only the first N frames of each split.
    support_radius: restrict L_r, L_s, L_g of the rows that use them to cells within this many
      cells of a measured input cell (run folders get _sup<R>; default: everywhere, as in the paper).
    ema_decay: keep a weight average (e.g. 0.999) in the runs trained; it does not change the trained weights.
    weights: score the trained weights (model) or the weight average of each run (ema; report file gets _ema).
    resume: reuse a finished checkpoint (same steps, model, losses, seed) instead of retraining it.
    json: print only the JSON.
  """
  from omnistair.recon.ablation import ROW_LABELS, AblationConfig, ablation_markdown, run_ablation

  try:
    seed_list = tuple(int(x) for x in seeds.split(",") if x.strip())
  except ValueError:
    raise UsageError(f"--seeds must be comma-separated integers, got {seeds!r}") from None
  row_list = ROW_LABELS if rows == "all" else tuple(x.strip() for x in rows.split(","))
  cfg = AblationConfig(data=data, eval_data=eval_data, out=out, steps=steps, batch_size=batch_size,
                       seeds=seed_list, rows=row_list, max_minutes=max_minutes, threads=threads,
                       max_eval_frames=max_eval_frames, support_radius=support_radius, ema_decay=ema_decay,
                       weights=weights, resume=resume, progress=not json)
  with values_are_user_errors():
    report = run_ablation(cfg)
  text = ablation_markdown(report)
  Path(out).mkdir(parents=True, exist_ok=True)
  stem = report_stem(seed_list, row_list, support_radius, weights)
  (Path(out) / f"{stem}.json").write_text(dumps(report, indent=1))
  (Path(out) / f"{stem}.md").write_text(text + "\n")
  if not json:
    print(text)
    print()
  print(dumps(report, indent=1))
  return 0
