"""`omnistair demo`: the main job on built-in defaults."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np


def main(out: Path = Path("demo_out"), terrain_spec: Path | None = None, seed: int = 0,
         with_baseline: bool = True, reconstruct: bool = True, recon_model: Path | None = None) -> int:
  """Walk the G1 over a stair course with the Mid-360, odometry and the rolling map; write figures.

  Args:
    out: output folder (PNG figures per phase, timeline.png, metrics.json).
    terrain_spec: YAML/JSON course; default: the built-in demo course with its omnidirectional route.
    seed: random seed of the LiDAR noise, ray drop and odometry drift.
    with_baseline: also run the probabilistic elevation-map baseline.
    reconstruct: run the shipped EGAU ONNX model on every raw map when it is available.
    recon_model: reconstruction ONNX file (default: the shipped egau.onnx; omnistair/assets also
      holds egau_int8.onnx and egau_light.onnx, faster on a CPU).
  """
  from rich.console import Console
  from rich.progress import Progress
  from rich.table import Table

  from omnistair.perception.recon_onnx import ReconModelError, ReconRunner, rolling_map_cfg
  from omnistair.sim.courses import demo_course, demo_route
  from omnistair.sim.evaluation import MapAccumulator
  from omnistair.sim.pipeline import MappingSim, PipelineCfg
  from omnistair.terrain.spec import load_terrain
  from omnistair import viz

  console = Console()
  if not console.is_terminal:
    console = Console(width=150)  # keep the table whole in logs and pipes
  out.mkdir(parents=True, exist_ok=True)
  spec = demo_course() if terrain_spec is None else load_terrain(terrain_spec)
  route = demo_route()
  if terrain_spec is not None:
    from omnistair.sim.courses import stairs_traversals

    flights = spec.stairs()
    if not flights:
      console.print("[red]the terrain has no stairs feature to walk[/red]")
      return 2
    route = stairs_traversals(flights[0])["forward_up"]
  recon = None
  if reconstruct:
    try:
      recon = ReconRunner(recon_model, num_threads=1)
    except ReconModelError as e:
      console.print(f"[yellow]reconstruction skipped: {e}[/yellow]")
  sim = MappingSim(spec, PipelineCfg(with_baseline=with_baseline, map=rolling_map_cfg(recon)), seed=seed)
  names = [s.name for s in route.segments]
  starts = np.concatenate([[0.0], np.cumsum([s.duration for s in route.segments])])
  phase_mid = (starts[:-1] + starts[1:]) / 2  # one figure per phase, at its midpoint
  n_steps = int(route.duration / sim.cfg.control_dt)
  rec = {k: [] for k in ("t", "cov", "cov_base", "fuse_ms", "extract_ms", "base_fuse_ms", "base_extract_ms",
                         "recon_ms")}
  per_phase: dict[str, MapAccumulator] = {}
  figure_steps: dict[str, object] = {}
  wall0 = time.perf_counter()
  with Progress(console=console, transient=True) as prog:
    task = prog.add_task("demo: walking the course", total=n_steps)
    for step in sim.run(route):
      prog.advance(task)
      phase = f"{step.segment:02d}_{names[step.segment]}"
      rec["t"].append(step.t)
      rec["cov"].append(step.local.coverage)
      rec["cov_base"].append(step.baseline.coverage if step.baseline is not None else np.nan)
      rec["fuse_ms"].append(step.fuse_ms)
      rec["extract_ms"].append(step.extract_ms)
      rec["base_fuse_ms"].append(step.baseline_fuse_ms)
      rec["base_extract_ms"].append(step.baseline_extract_ms)
      acc = per_phase.setdefault(phase, MapAccumulator())
      h = None
      if recon is not None:
        t0 = time.perf_counter()
        h = recon.reconstruct(step.local)[0].height
        rec["recon_ms"].append((time.perf_counter() - t0) * 1e3)
      acc.add_step(step, recon=h)
      mid = step.segment not in figure_steps and step.t >= phase_mid[step.segment]
      if mid and step.fused:
        snap = sim.map.snapshot
        figure_steps[step.segment] = (phase, step, snap.xyz.copy(), snap.confidence(step.t, sim.map.cfg.tau), h)
  wall = time.perf_counter() - wall0
  for phase, step, cloud, conf, rmap in figure_steps.values():
    viz.phase_figure(out / f"phase_{phase}.png", phase.replace("_", " "), spec, step, recon=rmap, cloud=cloud,
                     cloud_conf=conf, protect_radius=sim.map.cfg.protect_radius)
  t = np.array(rec["t"])
  phases = []
  t_acc = 0.0
  for s in route.segments:
    phases.append((t_acc, s.name))
    t_acc += s.duration
  lat = {"rolling map fusion": np.array(rec["fuse_ms"]), "rolling map extraction": np.array(rec["extract_ms"])}
  cov = {"rolling map": np.array(rec["cov"])}
  if with_baseline:
    lat["baseline fusion"] = np.array(rec["base_fuse_ms"])
    lat["baseline extraction"] = np.array(rec["base_extract_ms"])
    cov["probabilistic baseline"] = np.array(rec["cov_base"])
  viz.timeline_figure(out / "timeline.png", t, cov, lat, phases)

  metrics = {"seed": seed, "terrain": spec.name, "wall_s": wall, "sim_s": float(t[-1]) if t.size else 0.0,
             "phases": {}, "latency_ms": {}}
  for k, v in (("fusion", rec["fuse_ms"]), ("extraction", rec["extract_ms"]),
               ("baseline_fusion", rec["base_fuse_ms"]), ("baseline_extraction", rec["base_extract_ms"]),
               ("reconstruction", rec["recon_ms"])):
    v = np.asarray(v, float)
    v = v[np.isfinite(v)]
    if v.size:
      metrics["latency_ms"][k] = {"median": float(np.median(v)), "p99": float(np.percentile(v, 99))}
  for phase, acc in per_phase.items():
    metrics["phases"][phase] = acc.result()
  metrics["map_stats"] = dict(sim.map.stats)
  (out / "metrics.json").write_text(json.dumps(metrics, indent=2))

  table = Table(title=f"omnistair demo: {spec.name}, {metrics['sim_s']:.1f} s simulated in {wall:.1f} s")
  cols = ["phase", "frames", "cov", "raw G-MSE e-4", "raw E-MAE e-2", "raw F-MAE e-3"]
  if with_baseline:
    cols += ["base cov", "base E-MAE e-2"]
  if recon is not None:
    cols += ["EGAU G-MSE e-4 (all cells)", "EGAU E-MAE e-2 (all cells)"]
  for c in cols:
    table.add_column(c, justify="right", no_wrap=c == "phase")
  f = lambda v, s=1.0: "-" if v is None or not np.isfinite(v) else f"{v / s:.2f}"
  for phase, m in metrics["phases"].items():
    r = m["rolling_map"]
    row = [phase, str(m["frames"]), f(r["coverage"]), f(r["g_mse"], 1e-4), f(r["e_mae"], 1e-2), f(r["f_mae"], 1e-3)]
    if with_baseline:
      row += [f(m["baseline"]["coverage"]), f(m["baseline"]["e_mae"], 1e-2)]
    if recon is not None:
      row += [f(m["egau"]["g_mse"], 1e-4), f(m["egau"]["e_mae"], 1e-2)]
    table.add_row(*row)
  console.print(table)
  for k, v in metrics["latency_ms"].items():
    console.print(f"  {k:<22} median {v['median']:.3f} ms   p99 {v['p99']:.3f} ms")
  console.print(f"figures and metrics.json in {out.resolve()}")
  return 0
