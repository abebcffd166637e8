"""Table II ablation: the five rows trained on one dataset (or several) and evaluated on one, over seeds.

Run folders: ``OUT/<model>_<terms>`` for seed 0 and ``OUT/<model>_<terms>_seed<S>`` for seed S, so
rows trained separately with ``omnistair recon train --out`` into those folders are reused (a
finished checkpoint with the same steps, model, loss terms and seed is evaluated, not retrained).

With several seeds every metric is reported as the mean and the sample standard deviation
(ddof = 1) over seeds, and the full-vs-baseline comparison is made per seed and on the means.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from omnistair.errors import UsageError
from omnistair.perception.metrics import TABLE2_SCALE, in_table2_units
from omnistair.recon.compare import paired_bootstrap
from omnistair.recon.dataset import dataset_dirs
from omnistair.recon.evaluate import METRIC_KEYS, PAPER_TABLE2, checkpoint_predictor, evaluate, markdown_table
from omnistair.recon.checkpoint import load_checkpoint
from omnistair.recon.losses import LOSS_TERMS, LossConfig
from omnistair.recon.models import NetConfig
from omnistair.recon.train import TrainConfig, train

ABLATION_ROWS = (
  ("Baseline", "baseline", ("h", "e")),
  ("EGAU", "egau", ("h", "e")),
  ("EGAU +Lr", "egau", ("h", "e", "r")),
  ("EGAU +Lr+Ls", "egau", ("h", "e", "r", "s")),
  ("EGAU +Lr+Ls+Lg", "egau", LOSS_TERMS),
)
"""The five rows of Table II: (label, model, loss terms)."""
ROW_LABELS = tuple(r[0] for r in ABLATION_ROWS)
"""Labels of the five rows, in the paper's order."""
BASELINE, FULL = ROW_LABELS[0], ROW_LABELS[-1]


@dataclass(frozen=True)
class AblationConfig:
  data: str
  """Training data: a dataset directory, or several comma-separated (their train splits concatenated)."""
  eval_data: str | None = None
  """Dataset whose test and held-out splits score every row (default: the first directory of ``data``)."""
  out: str = "runs/ablation"
  steps: int = 2000
  batch_size: int = 64
  seeds: tuple[int, ...] = (0,)
  rows: tuple[str, ...] = ROW_LABELS
  """Labels of the rows to run (a subset of ``ABLATION_ROWS``, kept in the paper's order)."""
  max_minutes: float | None = None
  threads: int = 0
  max_eval_frames: int | None = None
  support_radius: int | None = None
  """``LossConfig.support_radius`` of the rows with L_r, L_s or L_g (their folders get ``_sup<R>``)."""
  ema_decay: float | None = None
  """Keep a weight average (``TrainConfig.ema_decay``) in the runs this ablation trains."""
  weights: str = "model"
  """Score the trained weights ("model") or each run's weight average ("ema", needs ``ema_decay``)."""
  resume: bool = True
  progress: bool = True
  net_kwargs: dict = field(default_factory=dict)
  """Further :class:`~omnistair.recon.models.NetConfig` fields, the same for every row (e.g. small
  ``encoder_channels`` in tests)."""
  train_kwargs: dict = field(default_factory=dict)
  """Further :class:`~omnistair.recon.train.TrainConfig` fields, the same for every run."""

  def __post_init__(self):
    bad = [r for r in self.rows if r not in ROW_LABELS]
    if bad:
      raise UsageError(f"unknown ablation rows {bad}; choose from {list(ROW_LABELS)}")
    if not self.seeds:
      raise UsageError("seeds must not be empty")
    if self.weights not in ("model", "ema"):
      raise UsageError(f"weights must be 'model' or 'ema', got {self.weights!r}")
    if self.weights == "ema" and self.ema_decay is None:
      raise UsageError("weights='ema' needs ema_decay (--ema-decay), so that runs keep a weight average")


def row_loss(terms: tuple[str, ...], support_radius: int | None = None) -> LossConfig:
  """Loss of one row: the support restriction only where a structure term (r, s, g) is on."""
  structural = any(t in terms for t in ("r", "s", "g"))
  return LossConfig(terms=terms, support_radius=support_radius if structural else None)


def run_dir(out: str | Path, model: str, terms: tuple[str, ...], seed: int, support_radius: int | None = None) -> Path:
  """Folder of one row and seed (seed 0 keeps the single-seed layout)."""
  radius = row_loss(terms, support_radius).support_radius
  name = f"{model}_{''.join(terms)}" + ("" if radius is None else f"_sup{radius}")
  return Path(out) / (name if seed == 0 else f"{name}_seed{seed}")


def _reusable(ck: Path, cfg: AblationConfig, model: str, terms: tuple[str, ...], seed: int) -> bool:
  if not (cfg.resume and ck.exists()):
    return False
  _, c = load_checkpoint(ck)
  tc, lc = c["train_config"], c["loss_config"]
  same = (tc.get("data") == cfg.data and tc.get("steps") == cfg.steps and tc.get("seed") == seed
          and c["net_config"]["model"] == model and tuple(lc["terms"]) == tuple(terms)
          and lc.get("support_radius") == row_loss(terms, cfg.support_radius).support_radius)
  same = same and (cfg.weights != "ema" or "ema" in c)
  return same and (c["step"] >= cfg.steps or cfg.max_minutes is not None)


def mean_std(values: list[float]) -> tuple[float, float | None]:
  """Mean and sample standard deviation (None for a single value)."""
  a = np.asarray(values, dtype=np.float64)
  return float(a.mean()), (float(a.std(ddof=1)) if a.size > 1 else None)


def summarize(per_seed: dict[str, dict[int, dict[str, float]]]) -> dict[str, dict[str, dict[str, float]]]:
  """{row: {"mean": {metric: v}, "std": {metric: v}, "n": seeds}} from {row: {seed: Table II metrics}}."""
  out = {}
  for label, by_seed in per_seed.items():
    ms = {k: mean_std([m[k] for m in by_seed.values()]) for k in METRIC_KEYS}
    out[label] = {"mean": {k: v[0] for k, v in ms.items()}, "std": {k: v[1] for k, v in ms.items()},
                  "n": len(by_seed)}
  return out


def full_vs_baseline(base: dict[str, float], full: dict[str, float]) -> dict:
  """Issue targets for one pair of Table II rows: beats on all four, E-MAE reduction, at/below the paper."""
  return {
    "beats_on_all_four": all(full[k] < base[k] for k in METRIC_KEYS),
    "beats_on": [k for k in METRIC_KEYS if full[k] < base[k]],
    "e_mae_reduction": 1.0 - full["e_mae"] / base["e_mae"],
    "at_or_below_paper": {k: full[k] <= PAPER_TABLE2[FULL][k] for k in METRIC_KEYS},
  }


def run_ablation(cfg: AblationConfig) -> dict:
  """Train (or reuse) and evaluate every requested row and seed; returns the JSON report."""
  eval_data = cfg.eval_data or (dataset_dirs(cfg.data) or [cfg.data])[0]
  report = {"data": cfg.data, "eval_data": eval_data, "steps": cfg.steps, "batch_size": cfg.batch_size,
            "seeds": list(cfg.seeds), "support_radius": cfg.support_radius, "max_minutes": cfg.max_minutes,
            "ema_decay": cfg.ema_decay, "weights": cfg.weights,
            "rows": []}
  per_seed = {"test": {}, "heldout": {}}
  refs, sums = None, {}
  for label, model, terms in ABLATION_ROWS:
    if label not in cfg.rows:
      continue
    for seed in cfg.seeds:
      run = run_dir(cfg.out, model, terms, seed, cfg.support_radius)
      ck = run / "last.pt"
      if not _reusable(ck, cfg, model, terms, seed):
        train(TrainConfig(data=cfg.data, out=str(run), net=NetConfig(model=model, **cfg.net_kwargs),
                          loss=row_loss(terms, cfg.support_radius),
                          steps=cfg.steps, batch_size=cfg.batch_size, seed=seed, threads=cfg.threads,
                          max_minutes=cfg.max_minutes, ema_decay=cfg.ema_decay, resume=cfg.resume,
                          progress=cfg.progress, **cfg.train_kwargs))
      pred, info = checkpoint_predictor(f"{ck}#ema" if cfg.weights == "ema" else ck)
      res = evaluate(pred, eval_data, ("test", "heldout"), name=label, max_frames=cfg.max_eval_frames,
                     references=refs is None, breakdowns=False, terrain_sums=label in (BASELINE, FULL))
      if refs is None:
        refs = {s: {k: v for k, v in e["rows"].items() if k in ("raw", "telea")} for s, e in res.items()}
      for s, e in res.items():
        per_seed[s].setdefault(label, {})[seed] = e["table2"][label]
      if "terrain_sums" in res.get("test", {}):
        sums[label, seed] = res["test"]["terrain_sums"]
      report["rows"].append({"label": label, "model": model, "loss_terms": list(terms), "seed": seed,
                             "params": info["params"], "steps_done": info["steps"], "wall_s": info["wall_s"],
                             "train_frames": info["train_frames"], "run": str(run),
                             **{s: e["table2"][label] for s, e in res.items()}})
  report["references"] = {s: {k: in_table2_units(v) for k, v in r.items()} for s, r in (refs or {}).items()}
  report["summary"] = {s: summarize(v) for s, v in per_seed.items() if v}
  test = per_seed["test"]
  if BASELINE in test and FULL in test:
    seeds = [s for s in cfg.seeds if s in test[BASELINE] and s in test[FULL]]
    means = report["summary"]["test"]
    report["full_vs_baseline"] = {
      "on_means": full_vs_baseline(means[BASELINE]["mean"], means[FULL]["mean"]),
      "per_seed": {str(s): {**full_vs_baseline(test[BASELINE][s], test[FULL][s]),
                            "terrain_bootstrap": paired_bootstrap({BASELINE: sums[BASELINE, s], FULL: sums[FULL, s]})}
                   for s in seeds},
    }
  return report


def _si(row: dict[str, float]) -> dict[str, float]:
  """Table II units back to SI (other keys, such as coverage, pass through)."""
  return {k: (v * TABLE2_SCALE[k] if k in TABLE2_SCALE else v) for k, v in row.items()}


def ablation_markdown(report: dict) -> str:
  """The report as the paper's table (mean +- std over seeds when there are several)."""
  marks = {label: tuple(terms) for label, _, terms in ABLATION_ROWS}
  seeds = report["seeds"]
  seed_txt = f"seed {seeds[0]}" if len(seeds) == 1 else f"mean +- std over seeds {', '.join(map(str, seeds))}"
  if report.get("support_radius") is not None:
    seed_txt += f"; L_r, L_s, L_g within {report['support_radius']} cells of a measurement"
  if report.get("weights") == "ema":
    seed_txt += f"; weight average, decay {report['ema_decay']}"
  md = []
  for split, title in (("test", "Table II (test split"),
                       ("heldout", "held-out families (narrow 0.20 m treads, 0.18-0.23 m risers")):
    summ = report["summary"].get(split)
    if not summ:
      continue
    rows = {k: _si(v["mean"]) for k, v in summ.items()}
    spread = {k: v["std"] for k, v in summ.items()} if len(seeds) > 1 else None
    md += [markdown_table(rows, title=f"{title}, {report['steps']} steps x batch {report['batch_size']}, {seed_txt})",
                          loss_marks=marks, coverage=False, spread=spread), ""]
  if report["references"].get("test"):
    md += [markdown_table({k: _si(v) for k, v in report["references"]["test"].items()},
                          title="references on the test split (raw: valid cells only)"), ""]
  md += [markdown_table({k: _si(v) for k, v in PAPER_TABLE2.items()}, title="the paper's Table II (for comparison)",
                        loss_marks=marks, coverage=False)]
  fvb = report.get("full_vs_baseline")
  if fvb:
    m = fvb["on_means"]
    md += ["", f"{FULL} vs {BASELINE} ({'means' if len(seeds) > 1 else seed_txt}): beats on all four = "
               f"{m['beats_on_all_four']} (better on {', '.join(m['beats_on']) or 'none'}), "
               f"E-MAE reduction = {100 * m['e_mae_reduction']:.1f} %"]
    for s, r in fvb["per_seed"].items():
      boot = r["terrain_bootstrap"]["against_reference"][FULL]
      ranges = ", ".join(f"{k} {100 * boot[k]['relative']:+.1f} % [{100 * boot[k]['interval'][0]:+.1f}, "
                         f"{100 * boot[k]['interval'][1]:+.1f}]" for k in METRIC_KEYS)
      md += [f"- seed {s}: better on {', '.join(r['beats_on']) or 'none'}, "
             f"E-MAE reduction = {100 * r['e_mae_reduction']:.1f} %; change against {BASELINE} with 95 % "
             f"terrain-bootstrap intervals ({r['terrain_bootstrap']['groups']} test terrains): {ranges}"]
  return "\n".join(md)

