"""`omnistair demo`: the main job on built-in defaults."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from omnistair.cli.map_flags import (DEFAULT_CELL_STATISTIC, DEFAULT_FLOATING_STEP, DEFAULT_MAX_RISE,
                                     DEFAULT_MAX_RISE_SLOPE, MapFlags, map_cfg_doc)

METRIC_UNITS = (("g_mse", "G-MSE", "cm²", 1e-4), ("e_mae", "E-MAE", "cm", 1e-2), ("f_mae", "F-MAE", "mm", 1e-3))
"""(metrics.json key, name, unit, SI size of the unit) of the summary's error columns."""

TABLE_LEGEND = (
  "cov: fraction of valid cells. G-MSE: mean squared height error, all scored cells (cm² = 1e-4 m²); "
  "E-MAE / F-MAE: mean absolute error on edge / flat cells (Table II). Each phase pools all cells of "
  "all its frames. raw and EGAU (same cells): the raw rolling map's valid cells; EGAU all cells: "
  "every cell, the unmeasured ones too; base: the baseline's own valid cells. '-': no such cells."
)


def _cell(v, unit: float = 1.0) -> str:
  """``v`` in ``unit``s in at most 5 characters up to 99999 (2, 1 or 0 decimals); '-' for no value."""
  if v is None or not np.isfinite(v):
    return "-"
  x = v / unit
  return f"{x:.2f}" if abs(x) < 9.995 else f"{x:.1f}" if abs(x) < 99.95 else f"{x:.0f}"


def summary_tables(phases: dict[str, dict], with_baseline: bool, with_recon: bool) -> list:
  """The demo's summary as rich Tables that fit 80 columns: the raw map against EGAU on the same
  cells (the raw map's valid cells), then EGAU on all cells and the baseline on its own cells."""
  from rich import box
  from rich.table import Table

  def table(title: str) -> Table:
    t = Table(title=title, box=box.SIMPLE_HEAD, collapse_padding=True, pad_edge=False, title_justify="left")
    t.add_column("phase", no_wrap=True)
    return t

  def col(t: Table, name: str) -> None:
    t.add_column(name, justify="right", overflow="fold")

  same = table("raw map vs EGAU on the same cells: the raw map's valid cells")
  col(same, "frames")
  col(same, "raw\ncov")
  for _, name, unit, _ in METRIC_UNITS:
    col(same, f"{name}\n{unit}\nraw")
    if with_recon:
      col(same, f"{name}\n{unit}\nEGAU")
  for phase, m in phases.items():
    r, e = m["rolling_map"], m.get("egau_on_raw_valid", {})
    row = [phase, str(m["frames"]), _cell(r["coverage"])]
    for key, _, _, si in METRIC_UNITS:
      row.append(_cell(r[key], si))
      if with_recon:
        row.append(_cell(e.get(key), si))
    same.add_row(*row)
  out = [same]
  if with_recon or with_baseline:
    other = table("EGAU on all cells; baseline on its own valid cells")
    if with_recon:
      for _, name, unit, _ in METRIC_UNITS:
        col(other, f"{name}\n{unit}\nEGAU\nall")
    if with_baseline:
      col(other, "base\ncov")
      for _, name, unit, _ in METRIC_UNITS:
        col(other, f"{name}\n{unit}\nbase")
    for phase, m in phases.items():
      row = [phase]
      if with_recon:
        row += [_cell(m["egau"][key], si) for key, _, _, si in METRIC_UNITS]
      if with_baseline:
        b = m["baseline"]
        row += [_cell(b["coverage"])] + [_cell(b[key], si) for key, _, _, si in METRIC_UNITS]
      other.add_row(*row)
    out.append(other)
  return out


def course_and_route(terrain_spec: Path | None):
  """(terrain, route): the built-in demo course and its omnidirectional route, or a course file and a
  forward ascent of its first flight (InputFileError for a course without stairs)."""
  from omnistair.errors import InputFileError
  from omnistair.sim.courses import demo_course, demo_route, stairs_traversals
  from omnistair.terrain.spec_file import load_terrain

  if terrain_spec is None:
    return demo_course(), demo_route()
  spec = load_terrain(terrain_spec)
  flights = spec.stairs()
  if not flights:
    raise InputFileError(f"{terrain_spec}: the terrain has no stairs feature to walk")
  return spec, stairs_traversals(flights[0])["forward_up"]


def recon_runner(reconstruct: bool, recon_model: Path | None, notes):
  """The EGAU runner on one thread, or None: reconstruction off, or the shipped model not installed (a
  note on ``notes``); a model the user named must load (its errors propagate)."""
  from omnistair.perception.recon_onnx import SHIPPED_MODEL, ReconRunner

  if not reconstruct:
    return None
  if recon_model is None and not SHIPPED_MODEL.exists():
    notes.print(f"[yellow]reconstruction skipped: the shipped model {SHIPPED_MODEL} is not installed[/yellow]")
    return None
  return ReconRunner(recon_model, num_threads=1)


def phase_starts(route) -> np.ndarray:
  """Start time of each route segment (phase), and the route's end: [segments + 1] (s)."""
  return np.concatenate([[0.0], np.cumsum([s.duration for s in route.segments])])


def walk(sim, route, recon, notes) -> tuple[dict, dict, dict, float]:
  """Run the route through the pipeline (and EGAU): (per-step records, {phase: MapAccumulator},
  {segment: figure inputs at the phase's midpoint}, wall time s)."""
  from rich.progress import Progress

  from omnistair.sim.evaluation import MapAccumulator

  names = [s.name for s in route.segments]
  starts = phase_starts(route)
  phase_mid = (starts[:-1] + starts[1:]) / 2  # one figure per phase, at its midpoint
  rec = {k: [] for k in ("t", "cov", "cov_base", "fuse_ms", "extract_ms", "base_fuse_ms", "base_extract_ms",
                         "recon_ms")}
  per_phase: dict[str, MapAccumulator] = {}
  figure_steps: dict[int, tuple] = {}
  wall0 = time.perf_counter()
  with Progress(console=notes, transient=True) as prog:
    task = prog.add_task("demo: walking the course", total=int(route.duration / sim.cfg.control_dt))
    for step in sim.run(route):
      prog.advance(task)
      phase = f"{step.segment:02d}_{names[step.segment]}"
      for k, v in (("t", step.t), ("cov", step.local.coverage), ("fuse_ms", step.fuse_ms),
                   ("cov_base", step.baseline.coverage if step.baseline is not None else np.nan),
                   ("extract_ms", step.extract_ms), ("base_fuse_ms", step.baseline_fuse_ms),
                   ("base_extract_ms", step.baseline_extract_ms)):
        rec[k].append(v)
      h = None
      if recon is not None:
        t0 = time.perf_counter()
        h = recon.reconstruct(step.local)[0].height
        rec["recon_ms"].append((time.perf_counter() - t0) * 1e3)
      per_phase.setdefault(phase, MapAccumulator()).add_step(step, recon=h)
      if step.segment not in figure_steps and step.t >= phase_mid[step.segment] and step.fused:
        snap = sim.map.snapshot
        figure_steps[step.segment] = (phase, step, snap.xyz.copy(), snap.confidence(step.t, sim.map.cfg.tau), h)
  return rec, per_phase, figure_steps, time.perf_counter() - wall0


def write_figures(out: Path, spec, sim, route, rec: dict, figure_steps: dict, recon, with_baseline: bool,
                  machine: dict, png_meta: dict) -> None:
  """One figure per phase and the coverage / latency timeline."""
  from omnistair import viz
  from omnistair.machine import machine_label

  for phase, step, cloud, conf, rmap in figure_steps.values():
    viz.phase_figure(out / f"phase_{phase}.png", phase.replace("_", " "), spec, step, recon=rmap, cloud=cloud,
                     cloud_conf=conf, protect_radius=sim.map.cfg.protect_radius, metadata=png_meta)
  phases = [(float(t0), s.name) for t0, s in zip(phase_starts(route), route.segments)]
  lat = {"rolling map fusion": np.array(rec["fuse_ms"]), "rolling map extraction": np.array(rec["extract_ms"])}
  cov = {"rolling map": np.array(rec["cov"])}
  if with_baseline:
    lat["baseline fusion"] = np.array(rec["base_fuse_ms"])
    lat["baseline extraction"] = np.array(rec["base_extract_ms"])
    cov["probabilistic baseline"] = np.array(rec["cov_base"])
  if recon is not None:
    lat[f"EGAU reconstruction ({recon.path.name}, 1 thread)"] = np.array(rec["recon_ms"])
  viz.timeline_figure(out / "timeline.png", np.array(rec["t"]), cov, lat, phases, machine=machine_label(machine),
                      metadata=png_meta)


def demo_metrics(spec, seed: int, rec: dict, per_phase: dict, wall: float, machine: dict, recon, model_sha: str,
                 map_stats: dict, map_cfg=None) -> dict:
  """metrics.json: the run, its latencies (median, p99), each phase's map scores, the map's counters (and, given
  its RollingMapCfg, the cell statistic and terrain band it used)."""
  from omnistair.sim.evaluation import CELL_SETS

  t = np.array(rec["t"])
  metrics = {"seed": seed, "terrain": spec.name, "wall_s": wall, "sim_s": float(t[-1]) if t.size else 0.0,
             "machine": machine,
             "recon_model": None if recon is None else {"file": str(recon.path), "sha256": model_sha},
             "cell_sets": {}, "phases": {}, "latency_ms": {}}
  for k, v in (("fusion", rec["fuse_ms"]), ("extraction", rec["extract_ms"]),
               ("baseline_fusion", rec["base_fuse_ms"]), ("baseline_extraction", rec["base_extract_ms"]),
               ("reconstruction", rec["recon_ms"])):
    v = np.asarray(v, float)
    v = v[np.isfinite(v)]
    if v.size:
      metrics["latency_ms"][k] = {"median": float(np.median(v)), "p99": float(np.percentile(v, 99))}
  for phase, acc in per_phase.items():
    metrics["phases"][phase] = acc.result()
  metrics["cell_sets"] = {k: v for k, v in CELL_SETS.items() if any(k in p for p in metrics["phases"].values())}
  metrics["map_stats"] = dict(map_stats)
  if map_cfg is not None:
    metrics.update(map_cfg_doc(map_cfg))
  return metrics


def main(out: Path = Path("demo_out"), terrain_spec: Path | None = None, seed: int = 0,
         with_baseline: bool = True, reconstruct: bool = True, recon_model: Path | None = None,
         cell_statistic: str = DEFAULT_CELL_STATISTIC, max_rise: str = DEFAULT_MAX_RISE,
         max_rise_slope: float = DEFAULT_MAX_RISE_SLOPE, floating_step: str = DEFAULT_FLOATING_STEP) -> int:
  """Walk the G1 over a stair course with the Mid-360, odometry and the rolling map; write figures.

  Args:
    out: output folder (PNG figures per phase, timeline.png, metrics.json).
    terrain_spec: YAML/JSON course; default: the built-in demo course with its omnidirectional route.
    seed: random seed of the LiDAR noise, ray drop and odometry drift.
    with_baseline: also run the probabilistic elevation-map baseline.
    reconstruct: run the EGAU ONNX model on every raw map (skipped with a note when the shipped
      model is not installed).
    recon_model: reconstruction ONNX file (default: the shipped egau.onnx; omnistair/assets also
      holds egau_int8.onnx and egau_light.onnx, faster on a CPU); a file given here that cannot be
      used is an error.
    cell_statistic: height of a map cell from its points: top, level, median or max (docs/perception.md).
    max_rise: terrain band: returns higher than max_rise + max_rise_slope * d above the soles (d: horizontal
      distance to the base) are dropped as structure overhead (m; none: no band; metrics.json
      map_stats.dropped_overhead).
    max_rise_slope: terrain band: its rise per metre of horizontal distance from the base.
    floating_step: 'top' statistic: a surface the robot cannot reach by steps of at most this (m) with air
      beneath it (a table top, a rail) reads the level beneath (none: kept; docs/perception.md).
  """
  from rich.console import Console

  from omnistair import viz
  from omnistair.errors import UsageError
  from omnistair.machine import machine_info, machine_label
  from omnistair.sim.pipeline import MappingSim, PipelineCfg
  from omnistair.strict_json import dumps

  if recon_model is not None and not reconstruct:
    raise UsageError(f"--recon-model {recon_model} with --no-reconstruct: the model would not run")
  map_flags = MapFlags.parse(cell_statistic, max_rise, max_rise_slope, floating_step)
  console = Console()
  if not console.is_terminal:
    console = Console(width=150)  # keep the table whole in logs and pipes
  notes = Console(stderr=True)
  spec, route = course_and_route(terrain_spec)
  recon = recon_runner(reconstruct, recon_model, notes)
  out.mkdir(parents=True, exist_ok=True)
  machine = machine_info()
  png_meta = {**viz.model_metadata(None if recon is None else recon.path), viz.MACHINE_KEY: machine_label(machine)}
  pipeline = PipelineCfg(with_baseline=with_baseline)
  pipeline = dataclasses.replace(pipeline, map=map_flags.apply(pipeline.map))
  sim = MappingSim(spec, pipeline, seed=seed)
  rec, per_phase, figure_steps, wall = walk(sim, route, recon, notes)
  write_figures(out, spec, sim, route, rec, figure_steps, recon, with_baseline, machine, png_meta)
  metrics = demo_metrics(spec, seed, rec, per_phase, wall, machine, recon, png_meta.get(viz.MODEL_SHA256_KEY),
                         sim.map.stats, sim.map.cfg)
  (out / "metrics.json").write_text(dumps(metrics, indent=2))  # strict JSON: null where a metric has no cells

  console.print(f"omnistair demo: {spec.name}, {metrics['sim_s']:.1f} s simulated in {wall:.1f} s "
                f"({machine_label(machine)})")
  for tab in summary_tables(metrics["phases"], with_baseline, recon is not None):
    console.print(tab)
  console.print(TABLE_LEGEND, style="dim")
  for k, v in metrics["latency_ms"].items():
    console.print(f"  {k:<22} median {v['median']:.3f} ms   p99 {v['p99']:.3f} ms")
  console.print(f"figures and metrics.json in {out.resolve()}")
  return 0
