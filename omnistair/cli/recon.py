"""`omnistair recon train|eval|compare|curves|export|ablation|...` and `omnistair bench recon`."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from omnistair.cli.flags import comma_list
from omnistair.cli.output import dumps as _dumps

TARGET_LATENCY_MS = 2.0
"""The paper's onboard figure (2 ms on an Orin NX GPU), asked of one CPU core here."""


def _loss_config(losses: str, lambda_e: float, lambda_r: float, lambda_s: float, lambda_g: float, alpha: float,
                 support_radius: int | None = None):
  from omnistair.recon.losses import LossConfig, parse_terms

  return LossConfig(terms=parse_terms(losses), lambda_e=lambda_e, lambda_r=lambda_r, lambda_s=lambda_s,
                    lambda_g=lambda_g, alpha=alpha, support_radius=support_radius)


def _widths(text: str, flag: str) -> tuple[int, ...] | None:
  """A width list flag (``--channels 16,48,96,224``) as a tuple of ints (None when empty)."""
  names = comma_list(text)
  if not names:
    return None
  try:
    widths = tuple(int(c) for c in names)
  except ValueError:
    raise ValueError(f"{flag} must be comma-separated integers, got {text!r}") from None
  return widths  # their count and sign: train.net_config_for


def train(data: str, model: str = "egau", losses: str = "h,e,r,s,g", out: str | None = None, steps: int = 2000,
          batch_size: int = 64, lr: float = 2e-3, seed: int = 0, width: int | None = None, channels: str = "",
          decoder_channels: str = "", device: str = "auto",
          threads: int = 0, max_minutes: float | None = None, train_frames: int | None = None,
          lambda_e: float = 1.0, lambda_r: float = 1.0, lambda_s: float = 5.0, lambda_g: float = 5.0,
          alpha: float = 1.0, support_radius: int | None = None, ema_decay: float | None = None,
          eval_every: int = 250, max_cell_offset: float | None = None, off_centre_input: bool = False,
          resume: bool = False, progress: bool = True) -> int:
  """Train EGAU or the late-branching baseline on a dataset from `omnistair data generate`.

  Args:
    data: dataset directory, or several comma-separated (their train and val splits are concatenated).
    model: egau, baseline or egau_light.
    losses: enabled loss terms, comma separated subset of h,e,r,s,g.
    out: run directory (default runs/recon/<model>_<losses>); holds last.pt and TensorBoard logs.
    steps: optimiser steps (cosine schedule over them).
    batch_size: frames per step.
    lr: peak AdamW learning rate.
    seed: seed of initialisation, batch sampling and augmentation.
    width: base width override (w, 2w, 4w, 8w).
    channels: every level's width, full resolution first, comma separated (e.g. 16,48,96,224;
      overrides --width).
    decoder_channels: the decoder's widths alone, full resolution first, comma separated (after
      --channels / --width; e.g. 32,32,96,224: a wider height stream at full resolution).
    device: auto (CUDA when present), cpu or cuda.
    threads: torch CPU threads (0: default).
    max_minutes: stop early after this wall time (the checkpoint keeps the step reached).
    train_frames: use only the first N training frames.
    lambda_e: weight of L_e.
    lambda_r: weight of L_r.
    lambda_s: weight of L_s.
    lambda_g: weight of L_g.
    alpha: adaptive amplification of L_g (Eq. 13).
    support_radius: apply L_r, L_s, L_g only within this many cells of a measured input cell
      (default: everywhere, as in the paper).
    ema_decay: also keep an exponential moving average of the weights (e.g. 0.999); load it as
      <out>/last.pt#ema in eval, compare and export.
    eval_every: validation metrics every N steps.
    max_cell_offset: take a measured cell as unmeasured when the centroid of its returns lies farther
      than this from its centre (cells, e.g. 0.25: the returns cover at most the far half), so a cell
      whose height comes from a sliver of the next tread is filled like a hole (needs cell_offset in
      the data; the exported file takes it as an input). Only a cell beside a step or a hole.
    off_centre_input: with --max-cell-offset, keep those cells measured and mark them in one more
      0/1 input channel instead (the network decides whether to trust them).
    resume: continue from <out>/last.pt.
    progress: show a progress bar.
  """
  from omnistair.recon.train import TrainConfig, train as run_train

  try:
    loss = _loss_config(losses, lambda_e, lambda_r, lambda_s, lambda_g, alpha, support_radius)
    if ema_decay is not None and not 0.0 < ema_decay < 1.0:
      raise ValueError(f"--ema-decay must lie in (0, 1), got {ema_decay}")
    if max_cell_offset is not None and not max_cell_offset > 0:
      raise ValueError(f"--max-cell-offset must be a positive number of cells, got {max_cell_offset}")
    if off_centre_input and max_cell_offset is None:
      raise ValueError("--off-centre-input needs --max-cell-offset (the rule whose cells it marks)")
    widths, dec_widths = _widths(channels, "--channels"), _widths(decoder_channels, "--decoder-channels")
  except ValueError as e:
    print(f"omnistair recon train: error: {e}", file=sys.stderr)
    return 2
  out = out or f"runs/recon/{model}_{''.join(loss.terms)}"
  cfg = TrainConfig(data=data, out=out, model=model, width=width, channels=widths, decoder_channels=dec_widths,
                    loss=loss, steps=steps, batch_size=batch_size,
                    lr=lr, seed=seed, device=device, threads=threads, max_minutes=max_minutes,
                    train_frames=train_frames, eval_every=eval_every, ckpt_every=eval_every, ema_decay=ema_decay,
                    max_cell_offset=max_cell_offset, off_centre_input=off_centre_input, resume=resume,
                    progress=progress)
  try:
    summary = run_train(cfg)
  except ValueError as e:
    print(f"omnistair recon train: error: {e}", file=sys.stderr)
    return 2
  print(_dumps(summary, indent=1))
  return 0


def evaluate(data: str, checkpoint: str | None = None, onnx: str | None = None, split: str = "test,heldout",
             max_frames: int | None = None, figures: str | None = None, json: bool = False) -> int:
  """Table II metrics of a network and of the raw and Telea-inpainting references on the same frames.

  Args:
    data: dataset directory.
    checkpoint: a torch checkpoint (last.pt, or last.pt#ema for its weight average); default: the
      shipped ONNX model.
    onnx: an ONNX file instead of a checkpoint.
    split: comma-separated splits to evaluate (test, heldout, val, train).
    max_frames: evaluate only the first N frames of each split.
    figures: write raw / reconstructed / ground truth / error figures per family to this directory.
    json: print JSON instead of Markdown.
  """
  from omnistair.recon.evaluate import checkpoint_predictor, evaluate as run_eval, markdown_table, onnx_predictor
  from omnistair.recon.evaluate import edge_markdown, region_markdown, save_figures

  if checkpoint and onnx:
    print("omnistair recon eval: error: give --checkpoint or --onnx, not both", file=sys.stderr)
    return 2
  pred, info = checkpoint_predictor(checkpoint) if checkpoint else onnx_predictor(onnx)
  name = info.get("model") or "network"
  res = run_eval(pred, data, comma_list(split), name=name,
                 max_frames=max_frames)
  if figures:
    info["figures"] = save_figures(pred, data, figures)
  if json:
    print(_dumps({"model": info, "results": res}, indent=1))
  else:
    print(f"model: {info}")
    for s, entry in res.items():
      print()
      print(markdown_table(entry["rows"], title=f"{s} split, {entry['frames']} frames"))
      for key, what in (("families", "per family"), ("coverage", "per input coverage (fraction of valid cells)")):
        if entry.get(key):
          group_rows = {f"{g} ({d['frames']})": d["rows"][name] for g, d in entry[key].items()}
          print()
          print(markdown_table(group_rows, title=f"{s}: {name} {what}", coverage=False))
      if entry.get("edges"):
        print()
        print(edge_markdown(entry["edges"], title=f"{s}: {name} E-MAE per edge class (seen from the robot; "
                                                  "raw: the input map on its measured cells)"))
      if entry.get("regions"):
        print()
        print(region_markdown(entry["regions"], title=f"{s}: {name} G-MSE per region (parts sum to G-MSE; "
                                                      "raw: the input map on its measured cells)"))
  return 0


def _labelled(command: str, items: str, labels: str | None, least: int, what: str) -> dict[str, str] | None:
  """{label: path} of the comma-separated ``items`` named by ``labels`` (default: the paths); None, with the
  error printed, unless there are ``least`` (1 or 2) or more of them and as many distinct labels."""
  paths = list(comma_list(items))
  names = paths if labels is None else [x.strip() for x in labels.split(",")]
  if len(paths) < least or len(names) != len(paths) or len(set(names)) != len(names):
    print(f"omnistair {command}: error: need {('one', 'two')[least - 1]} or more {what} and as many distinct labels; "
          f"got {len(paths)} {what}, labels {names}", file=sys.stderr)
    return None
  return dict(zip(names, paths))


def compare(data: str, models: str, labels: str | None = None, split: str = "test", max_frames: int | None = None,
            resamples: int = 2000, seed: int = 0, json: bool = False) -> int:
  """Score several models on the same frames; relative change of each against the first with a paired
  terrain-bootstrap interval (are the differences larger than the luck of the terrain draw?).

  Args:
    data: dataset directory, or several comma-separated (their splits are pooled; terrains stay apart).
    models: comma-separated checkpoints (last.pt) or ONNX files; the first is the reference.
      ``a.pt+b.pt`` is an ensemble (mean of the members' outputs); ``a.pt#ema`` is a run's weight average.
    labels: comma-separated names of the models (default: the file paths).
    split: the split to score (test, heldout, val, train).
    max_frames: only the first N frames of the split of each dataset.
    resamples: bootstrap resamples.
    seed: seed of the resampling.
    json: print JSON instead of Markdown.
  """
  from omnistair.perception.metrics import TABLE2_SCALE, TABLE2_TITLES
  from omnistair.recon.compare import comparison_markdown, group_sums, load_scored_frames, paired_bootstrap
  from omnistair.recon.evaluate import model_predictor

  named = _labelled("recon compare", models, labels, 2, "models")
  if named is None:
    return 2
  try:
    fr, groups = load_scored_frames(data, split, max_frames)
    sums = {}
    for name, path in named.items():
      pred = model_predictor(path)
      sums[name] = group_sums(pred(fr.raw, fr.invalid, fr.cell_inputs())[0], fr.gt, groups)
    result = paired_bootstrap(sums, resamples=resamples, seed=seed)
  except ValueError as e:
    print(f"omnistair recon compare: error: {e}", file=sys.stderr)
    return 2
  result.update(data=data, split=split, frames=len(fr))
  if json:
    print(_dumps(result, indent=1))
  else:
    print(comparison_markdown(result, TABLE2_SCALE, TABLE2_TITLES,
                              title=f"{data} {split}: {len(fr)} frames, Table II units"))
  return 0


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
  from omnistair.recon.train import CheckpointError

  named = _labelled("recon curves", checkpoints, labels, 1, "checkpoints")
  if named is None:
    return 2
  try:
    got = {n: validation_curve(p) for n, p in named.items()}
    text = _dumps(got, indent=1) if json else curves_markdown(got, every)
  except (CheckpointError, ValueError) as e:
    print(f"omnistair recon curves: error: {e}", file=sys.stderr)
    return 2
  print(text)
  return 0


def export(checkpoint: str, out: str = "omnistair/assets/egau.onnx", opset: int = 18,
           check_data: str | None = None, channel_multiple: int = 16) -> int:
  """Export a checkpoint to a single-file ONNX with metadata; optionally check parity on real frames.

  Args:
    checkpoint: torch checkpoint (last.pt, or last.pt#ema for its weight average).
    out: ONNX file to write.
    opset: ONNX opset.
    check_data: dataset directory: compare torch and onnxruntime on its test split (max |dh| in m).
    channel_multiple: zero-pad the hidden channels to this multiple (16: AVX-512's block, also AVX2's
      8 x 2) so onnxruntime runs every convolution in its blocked x86 kernels; same outputs. 1: off.
  """
  from omnistair.recon.export import export_onnx

  try:
    meta = export_onnx(checkpoint, out, opset, channel_multiple)
  except ValueError as e:  # CheckpointError included
    print(f"omnistair recon export: error: {e}", file=sys.stderr)
    return 2
  size = Path(out).stat().st_size
  print(f"wrote {out} ({size / 1e6:.2f} MB, {meta['omnistair.params']} params)")
  if check_data:
    import numpy as np

    from omnistair.perception.recon_onnx import ReconRunner
    from omnistair.recon.dataset import load_split
    from omnistair.recon.train import load_checkpoint, predict

    fr = load_split(check_data, "test", 512)
    model, _ = load_checkpoint(checkpoint)
    th, te = predict(model, fr.raw, fr.invalid, fr.cell_inputs())
    r = ReconRunner(out).run(fr.raw, fr.invalid, fr.cell_inputs())
    print(_dumps({"frames": len(fr), "max_abs_height_m": float(np.abs(th - r.height).max()),
                       "max_abs_edge_prob": float(np.abs(te - r.edge_prob).max())}))
  return 0


def pad(onnx: str, out: str | None = None, multiple: int = 16, check_frames: int = 64) -> int:
  """Zero-pad the hidden channels of a float reconstruction ONNX (one the export wrote without
  padding, e.g. an older shipped file) to a multiple of the x86 SIMD block, and give its Resizes constant
  scales (the shape arithmetic they read dropped); prints what changed and the largest output difference
  on random maps.

  Args:
    onnx: float ONNX file.
    out: file to write (default: overwrite --onnx).
    multiple: channel multiple (16 for AVX-512 and AVX2).
    check_frames: random sparse maps on which the padded and the original outputs are compared.
  """
  import numpy as np
  import onnx as onnx_lib

  from omnistair.perception.recon_onnx import ReconModelError, ReconRunner
  from omnistair.perception.recon_profile import random_inputs
  from omnistair.recon.padding import pad_for_cpu, save_onnx

  out = out or onnx
  try:
    src = ReconRunner(onnx)  # validates the file: exists, omnistair model, our grid
    proto, counts = pad_for_cpu(onnx_lib.load(onnx), multiple)
  except (ReconModelError, ValueError) as e:
    print(f"omnistair recon pad: error: {e}", file=sys.stderr)
    return 2
  save_onnx(proto, out)
  h, inv, cells = random_inputs(src.cell_inputs, check_frames)
  a, b = src.run(h, inv, cells), ReconRunner(out).run(h, inv, cells)
  print(f"wrote {out}: {counts['convs_widened']} convs widened to a multiple of {multiple}, "
        f"{counts['resizes_with_scales']} resizes given constant scales, "
        f"{counts['nodes_dropped']} unused nodes dropped")
  print(_dumps({"frames": check_frames, "max_abs_height_diff_m": float(np.abs(a.height - b.height).max()),
                     "max_abs_edge_prob_diff": float(np.abs(a.edge_prob - b.edge_prob).max())}))
  return 0


def quantize(data: str, onnx: str = "omnistair/assets/egau.onnx", out: str = "omnistair/assets/egau_int8.onnx",
             frames: int = 256, seed: int = 0, check_frames: int = 512) -> int:
  """Int8 (static QDQ) copy of a reconstruction ONNX, calibrated on training frames; prints its size and
  its difference from the float model on test frames.

  Args:
    data: dataset directory (or several, comma-separated); calibration frames come from the train split.
    onnx: float ONNX file to quantize.
    out: int8 ONNX file to write.
    frames: calibration frames (drawn at random with --seed).
    seed: seed of the calibration draw.
    check_frames: test-split frames on which the int8 and float outputs are compared.
  """
  import numpy as np

  from omnistair.perception.recon_onnx import ReconModelError, ReconRunner
  from omnistair.recon.dataset import DatasetError, load_splits
  from omnistair.recon.quantize import quantize_onnx

  try:
    info = quantize_onnx(onnx, out, load_splits(data, "train"), frames=frames, seed=seed, data=data)
  except (ReconModelError, DatasetError, ValueError) as e:
    print(f"omnistair recon quantize: error: {e}", file=sys.stderr)
    return 2
  print(f"wrote {out} ({Path(out).stat().st_size / 1e6:.2f} MB; {len(info['float_nodes'])} full-resolution convs, "
        f"pools and concats kept float; calibrated on {info['calibration']['frames']} train frames)")
  fr = load_splits(data, "test", check_frames)
  if len(fr):
    c = fr.cell_inputs()
    a, b = ReconRunner(onnx).run(fr.raw, fr.invalid, c), ReconRunner(out).run(fr.raw, fr.invalid, c)
    d = np.abs(a.height - b.height)
    print(_dumps({"frames": len(fr), "mean_abs_height_diff_m": float(d.mean()),
                       "max_abs_height_diff_m": float(d.max()),
                       "max_abs_edge_prob_diff": float(np.abs(a.edge_prob - b.edge_prob).max())}))
  return 0


def _latency(runner, iters: int, warmup: int) -> dict[str, float]:
  import numpy as np

  from omnistair.perception.recon_profile import random_inputs

  h, inv, cells = random_inputs(runner.cell_inputs)
  for _ in range(warmup):
    runner.run(h, inv, cells)
  ts = np.empty(iters)
  for k in range(iters):
    t0 = time.perf_counter()
    runner.run(h, inv, cells)
    ts[k] = time.perf_counter() - t0
  return {"median": float(np.median(ts) * 1e3), "p99": float(np.percentile(ts, 99) * 1e3)}


def bench_model(path: str | None, iters: int = 500, warmup: int = 50) -> dict:
  import os

  import onnx

  from omnistair.perception.recon_onnx import ReconRunner
  from omnistair.recon.padding import PADDING_KEY, conv_macs

  one = ReconRunner(path, num_threads=1)
  allt = ReconRunner(path, num_threads=0)
  a = _latency(one, iters, warmup)
  b = _latency(allt, iters, warmup)
  macs = conv_macs(onnx.load(str(one.path)))
  return {"model": str(one.path), "params": one.params, "providers": one.providers, "cpu_count": os.cpu_count(),
          "channel_multiple": int(one.metadata.get(PADDING_KEY, 1)), "conv_macs": macs,
          "gmacs_per_s_1thread": None if macs is None else macs / a["median"] / 1e6,
          "latency_ms_median_1thread": a["median"], "latency_ms_p99_1thread": a["p99"],
          "latency_ms_median_allthreads": b["median"], "latency_ms_p99_allthreads": b["p99"],
          "target_ms": TARGET_LATENCY_MS, "meets_target_1thread": a["median"] <= TARGET_LATENCY_MS,
          "over_target_ms_1thread": max(0.0, a["median"] - TARGET_LATENCY_MS)}


def bench(onnx: str | None = None, light: bool = True, iters: int = 500, warmup: int = 50, json: bool = False) -> int:
  """Batch-1 latency (median, p99) of the reconstruction ONNX on one thread and on all threads.

  Args:
    onnx: ONNX file (default: the shipped omnistair/assets/egau.onnx).
    light: also time the shipped variants, light (egau_light.onnx) and int8 (egau_int8.onnx), when present.
    iters: timed runs per setting.
    warmup: untimed runs first.
    json: print JSON.
  """
  from omnistair.machine import machine_info, machine_label
  from omnistair.perception.recon_onnx import SHIPPED_INT8_MODEL, SHIPPED_LIGHT_MODEL

  res = bench_model(onnx, iters, warmup)
  res["machine"] = machine_info(1)  # figures on 1 thread; *_allthreads on machine.logical_cores
  label = machine_label(res["machine"])
  variants = [("light", SHIPPED_LIGHT_MODEL), ("int8", SHIPPED_INT8_MODEL)]
  for key, path in variants:
    if light and onnx is None and path.exists():
      res[key] = bench_model(str(path), iters, warmup)
  if json:
    print(f"bench recon: {label}", file=sys.stderr)
    print(_dumps(res, indent=1))
  else:
    print(f"machine: {label}")
    for r in [res] + [res[k] for k, _ in variants if k in res]:
      work = "" if r["conv_macs"] is None else (
        f"{r['conv_macs'] / 1e6:.1f} M conv multiply-adds (channels padded to {r['channel_multiple']}), "
        f"{r['gmacs_per_s_1thread']:.1f} G/s on 1 thread; ")
      print(f"{r['model']}: {r['params']} params; {work}batch 1: "
            f"1 thread median {r['latency_ms_median_1thread']:.3f} ms p99 {r['latency_ms_p99_1thread']:.3f} ms; "
            f"all threads median {r['latency_ms_median_allthreads']:.3f} ms "
            f"p99 {r['latency_ms_p99_allthreads']:.3f} ms; target {r['target_ms']} ms on one core: "
            + ("met" if r["meets_target_1thread"] else f"missed by {r['over_target_ms_1thread']:.3f} ms"))
  return 0


def profile(onnx: str | None = None, runs: int = 200, warmup: int = 20, json: bool = False) -> int:
  """Where a reconstruction ONNX spends its time on one thread (onnxruntime's per-node profile): time per
  op type, and per resolution level the convolutions' multiply-adds, weights, time and rate.

  Args:
    onnx: ONNX file (default: the shipped omnistair/assets/egau.onnx).
    runs: profiled runs (batch 1).
    warmup: runs left out first.
    json: print JSON.
  """
  from omnistair.perception.recon_onnx import ReconModelError
  from omnistair.perception.recon_profile import profile_recon

  try:
    res = profile_recon(onnx, runs, warmup)
  except (ReconModelError, ValueError) as e:
    print(f"omnistair recon profile: error: {e}", file=sys.stderr)
    return 2
  if json:
    print(_dumps(res, indent=1))
    return 0
  print(f"{res['model']}: {res['runs']} runs on 1 thread, median {res['run_us_median']:.0f} us with profiling")
  for lv in res["conv_levels"]:
    work = "" if lv["macs"] is None else (f"{lv['macs'] / 1e6:.1f} M multiply-adds, "
                                          f"{lv['weights'] / 1e3:.0f} k weights, {lv['gmacs_per_s']:.1f} G/s, ")
    print(f"  convs at {lv['size'][0]} x {lv['size'][1]}: {lv['nodes']} nodes, {work}{lv['us_per_run']:.0f} us")
  print("  per op type (us per run): " + ", ".join(f"{k} {v:.0f}" for k, v in res["ops_us_per_run"].items()))
  return 0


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
    print(f"omnistair recon ablation: error: --seeds must be comma-separated integers, got {seeds!r}", file=sys.stderr)
    return 2
  row_list = ROW_LABELS if rows == "all" else tuple(x.strip() for x in rows.split(","))
  cfg = AblationConfig(data=data, eval_data=eval_data, out=out, steps=steps, batch_size=batch_size,
                       seeds=seed_list, rows=row_list, max_minutes=max_minutes, threads=threads,
                       max_eval_frames=max_eval_frames, support_radius=support_radius, ema_decay=ema_decay,
                       weights=weights, resume=resume, progress=not json)
  try:
    report = run_ablation(cfg)
  except ValueError as e:
    print(f"omnistair recon ablation: error: {e}", file=sys.stderr)
    return 2
  text = ablation_markdown(report)
  Path(out).mkdir(parents=True, exist_ok=True)
  stem = report_stem(seed_list, row_list, support_radius, weights)
  (Path(out) / f"{stem}.json").write_text(_dumps(report, indent=1))
  (Path(out) / f"{stem}.md").write_text(text + "\n")
  if not json:
    print(text)
    print()
  print(_dumps(report, indent=1))
  return 0
