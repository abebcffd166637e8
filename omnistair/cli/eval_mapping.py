"""`omnistair eval mapping`: rolling map vs probabilistic baseline, per walking direction."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np

from omnistair.cli.flags import JsonFlag, terrain_or_demo
from omnistair.cli.output import print_json
from omnistair.errors import InputFileError

DIRECTIONS = ("forward_up", "forward_down", "backward_up", "backward_down", "lateral_up", "lateral_down",
              "in_place_landing")
KEYS = ("coverage", "g_mse", "e_mae", "f_mae", "f_rgh")
ABOVE_FLOOR = 0.5
"""m; a floor cell reading more than this above the ground truth holds structure (the target: < 1 %)."""
MAPS = ("rolling_map", "baseline", "egau")


def _maps_of(step, recon: np.ndarray | None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
  """name -> (height [NX, NY], valid [NX, NY]) of the maps of one step (EGAU: every cell)."""
  out = {"rolling_map": (step.local.height, step.local.valid)}
  if step.baseline is not None:
    out["baseline"] = (step.baseline.height, step.baseline.valid)
  if recon is not None:
    out["egau"] = (recon, np.ones(recon.shape, bool))
  return out


class FloorStats:
  """Floor cells (ground truth on the ground plane, z = 0): share reading > :data:`ABOVE_FLOOR` above the
  ground truth, mean over frames of the per-frame std of (map - truth), and the mean (map - truth); and the
  share on the clear floor, the floor cells no post or leg of a structure stands on
  (``omnistair.terrain.footprints``: a map that reads those high reads the post)."""

  def __init__(self):
    self.cells = {m: 0 for m in MAPS}
    self.above = {m: 0 for m in MAPS}
    self.clear_cells = {m: 0 for m in MAPS}
    self.clear_above = {m: 0 for m in MAPS}
    self.err_sum = {m: 0.0 for m in MAPS}
    self.stds = {m: [] for m in MAPS}
    self.frames = 0

  def add(self, gt_world: np.ndarray, gt: np.ndarray, maps: dict, on_parts: np.ndarray | None = None) -> None:
    """One frame: world ground truth, local ground truth, the maps (name -> (height, valid)) and the cells
    a structure's post or leg occupies (None: none). Each [NX, NY]."""
    floor = np.abs(gt_world) < 1e-6  # [NX, NY]
    clear = floor if on_parts is None else floor & ~on_parts
    self.frames += 1
    for m, (h, valid) in maps.items():
      diff = h - gt  # [NX, NY]
      err = diff[floor & valid]  # [K]
      self.cells[m] += int(err.size)
      self.above[m] += int((err > ABOVE_FLOOR).sum())
      clear_err = diff[clear & valid]  # [K']
      self.clear_cells[m] += int(clear_err.size)
      self.clear_above[m] += int((clear_err > ABOVE_FLOOR).sum())
      self.err_sum[m] += float(err.sum())
      if err.size >= 10:
        self.stds[m].append(float(err.std()))

  def merge(self, other: FloorStats) -> None:
    self.frames += other.frames
    for m in MAPS:
      for name in ("cells", "above", "clear_cells", "clear_above", "err_sum", "stds"):
        getattr(self, name)[m] += getattr(other, name)[m]

  def result(self) -> dict:
    out = {"frames": self.frames}
    for m in MAPS:
      n, nc = self.cells[m], self.clear_cells[m]
      if m == "egau" and n == 0:
        continue
      out[m] = {"floor_cells": n, "share_above_0_5m": self.above[m] / n if n else None,
                "clear_floor_cells": nc, "clear_share_above_0_5m": self.clear_above[m] / nc if nc else None,
                "floor_std": float(np.mean(self.stds[m])) if self.stds[m] else None,
                "floor_bias": self.err_sum[m] / n if n else None}
    return out


class TreadStats:
  """Per tread of one flight: cells wholly on the tread's top (in the true foot frame), mean map - truth."""

  def __init__(self, flight):
    self.f = flight
    self.n = len(flight.treads)
    self.cells = {m: np.zeros(self.n, np.int64) for m in MAPS}
    self.err_sum = {m: np.zeros(self.n) for m in MAPS}

  def add(self, world_xy: np.ndarray, gt: np.ndarray, maps: dict) -> None:
    from omnistair.grid import GRID

    f, half = self.f, GRID.resolution / 2
    c, s = np.cos(f.yaw), np.sin(f.yaw)
    dx, dy = world_xy[..., 0] - f.origin[0], world_xy[..., 1] - f.origin[1]
    u, v = c * dx + s * dy, -s * dx + c * dy  # [NX, NY]
    starts = f.step_starts()
    k = np.searchsorted(np.cumsum(f.treads), u, side="right")  # [NX, NY] tread index
    kc = np.clip(k, 0, self.n - 1)
    on = (u - half >= starts[kc]) & (u + half <= starts[kc] + np.asarray(f.treads)[kc]) & (k < self.n)
    on &= np.abs(v) + half <= f.width / 2
    for m, (h, valid) in maps.items():
      sel = on & valid
      self.cells[m] += np.bincount(kc[sel], minlength=self.n)
      self.err_sum[m] += np.bincount(kc[sel], weights=(h - gt)[sel], minlength=self.n)

  def result(self) -> dict:
    heights = self.f.step_heights()
    treads = []
    for k in range(self.n):
      row = {"index": k, "true_height": float(heights[k])}
      for m in MAPS:
        n = int(self.cells[m][k])
        if m == "egau" and not self.cells[m].any():
          continue
        row[m] = {"cells": n, "mean_error": float(self.err_sum[m][k] / n) if n else None}
      treads.append(row)
    worst = {}
    for m in MAPS:
      errs = [abs(t[m]["mean_error"]) for t in treads if m in t and t[m]["mean_error"] is not None]
      if m in treads[0] or m != "egau":
        worst[m] = max(errs) if errs else None
    return {"tread_kind": self.f.tread_kind, "treads": treads, "max_abs_mean_error": worst}


def _has_see_through(spec) -> bool:
  return any(f.tread_kind != "solid" for f in spec.stairs())


def evaluate_mapping(spec, seed: int = 0, warmup: float = 1.5, speed: float = 0.6, lateral_speed: float = 0.5,
                     cell_statistic: str | None = None, noiseless: bool = False, egau: str = "auto",
                     structure_max_length: float = 6.0, map_cfg=None):
  """Walk every stairs feature in every direction and every structure (through, under, past it);
  returns the JSON document (see `main`). ``map_cfg``: a whole ``RollingMapCfg`` (then
  ``cell_statistic`` is not used), e.g. ``max_rise=None`` for a rolling map without the terrain band.

  Only the last segment of each route is scored (the walk itself, or the stepping in place after
  walking onto the landing); the segments before it populate the map as an approach would.
  """
  from omnistair.perception.rolling_map import RollingMapCfg
  from omnistair.sim.courses import stairs_traversals, structure_routes
  from omnistair.sim.evaluation import MapAccumulator
  from omnistair.sim.motion import Route, Segment
  from omnistair.sim.pipeline import MappingSim, PipelineCfg, noiseless_sensing
  from omnistair.terrain.footprints import all_standing_parts, cells_on_parts

  from omnistair.grid import GRID

  if map_cfg is None:
    map_cfg = RollingMapCfg(cell_statistic=cell_statistic or RollingMapCfg.cell_statistic)
  use_egau = egau == "on" or (egau == "auto" and (bool(spec.structures()) or _has_see_through(spec)))
  runner = None
  if use_egau:
    from omnistair.perception.recon_onnx import ReconRunner

    runner = ReconRunner(num_threads=1)
  doc = {"terrain": spec.name, "seed": seed, "cell_statistic": map_cfg.cell_statistic,
         "max_rise": map_cfg.max_rise, "noiseless": noiseless,
         "speed": speed, "lateral_speed": lateral_speed, "egau_model": runner.path.name if runner else None,
         "routes": {}, "per_direction": {}}
  lidar_cfg, odom_cfg = noiseless_sensing() if noiseless else (None, None)
  per_dir: dict[str, MapAccumulator] = {d: MapAccumulator() for d in DIRECTIONS}
  treads = [TreadStats(f) for f in spec.stairs()]
  floor_all, floor_routes = FloorStats(), {}
  walks = [(f"stairs{fi}/{name}", name, route, 1000 * fi)
           for fi, flight in enumerate(spec.stairs())
           for name, route in stairs_traversals(flight, speed, lateral_speed).items()]
  walks += [(key, None, route, 500 + 1000 * k)
            for k, (key, route) in enumerate(structure_routes(spec, speed, structure_max_length).items())]
  centers = GRID.centers_xy()
  parts = all_standing_parts(spec)
  for key, direction, route, seed_offset in walks:
    # Stand still for `warmup` s first so the map is populated as it would be when walking up to the stairs.
    route = Route(route.start_xy, route.start_yaw, (Segment(warmup, gait=False, name="warmup"),) + route.segments)
    sim = MappingSim(spec, PipelineCfg(map=map_cfg), seed=seed + seed_offset, lidar_cfg=lidar_cfg, odom_cfg=odom_cfg)
    acc, floor = MapAccumulator(), FloorStats()
    last = len(route.segments) - 1
    for step in sim.run(route):
      if step.segment != last:
        continue
      recon = runner.reconstruct(step.local)[0].height if runner else None
      acc.add_step(step, recon)
      if direction is not None:
        per_dir[direction].add_step(step, recon)
      maps = _maps_of(step, recon)
      world_xy = step.frame_true.to_world_xy(centers)
      on_parts = cells_on_parts(parts, world_xy, step.frame_true.yaw, GRID.resolution / 2) if parts else None
      floor.add(step.gt + step.frame_true.z, step.gt, maps, on_parts)
      for t in treads:
        t.add(world_xy, step.gt, maps)
    doc["routes"][key] = acc.result()
    if direction is None:
      floor_routes[key] = floor.result()
    floor_all.merge(floor)
  for d, acc in per_dir.items():
    doc["per_direction"][d] = acc.result()
  doc["floor"] = {"all_routes": floor_all.result(), "structure_routes": floor_routes}
  doc["treads"] = {f"stairs{fi}": t.result() for fi, t in enumerate(treads)}
  return doc


def main(terrain_spec: Path | None = None, seed: int = 0, cell_statistic: str | None = None,
         noiseless: bool = False, egau: Literal["auto", "on", "off"] = "auto", json_out: JsonFlag = False) -> int:
  """Coverage and error (G-MSE, E-MAE, F-MAE, F-Rgh on valid cells) of both maps per direction, the
  floor under structures and each tread's height.

  Every stairs feature of the spec is walked along its centre line forward, backward and sideways,
  up and down (0.6 m/s; 0.5 m/s sideways), plus stepping in place on its landing. Every structure
  (ceiling slab, door frame, table, handrail, overhead flight) is walked under, through or past in a
  straight line at 0.6 m/s (``omnistair.sim.courses.structure_routes``).

  JSON keys: ``per_direction.<direction>.{frames, rolling_map, baseline[, egau, egau_on_raw_valid]}.{coverage,
  g_mse, e_mae, f_mae, f_rgh}`` (SI units: m^2, m, m, m/m) and the same per route under ``routes``;
  ``floor.{all_routes, structure_routes.<route>}.<map>.{floor_cells, share_above_0_5m, clear_floor_cells,
  clear_share_above_0_5m, floor_std, floor_bias}``: valid cells whose ground truth is the floor (z = 0), the
  share of them reading more than 0.5 m above it, the same on the clear floor (no post or leg of a
  structure stands on the cell), the per-frame std of map - truth averaged over frames (m) and the mean
  map - truth (m); ``treads.stairs<i>.treads[k].<map>.{cells, mean_error}``: cells wholly on tread k's
  top, mean map - truth (m), and ``max_abs_mean_error`` per map. ``<map>``: rolling_map, baseline and
  (with EGAU) egau, the shipped model's reconstruction on every cell.

  Args:
    terrain_spec: YAML/JSON course (default: the built-in demo course).
    seed: simulation seed.
    cell_statistic: rolling-map cell statistic (default: the rolling map's; see docs/perception.md).
    noiseless: no range noise and perfect odometry (ray drop and occlusion kept), to measure the
      error the 2.5D rasterization alone leaves (riser faces inside edge cells).
    egau: reconstruct every scored map with the shipped EGAU (auto: when the spec has structures or
      open / grated treads).
    json_out: print JSON instead of a table.
  """
  from omnistair.errors import UsageError
  from omnistair.perception.rolling_map import RollingMapCfg
  try:
    RollingMapCfg(cell_statistic=cell_statistic or RollingMapCfg.cell_statistic)
  except ValueError as e:
    raise UsageError(f"--cell-statistic: {e}") from e
  spec = terrain_or_demo(terrain_spec)
  if not spec.stairs() and not spec.structures():
    raise InputFileError(f"{terrain_spec}: the terrain {spec.name!r} has no stairs feature or structure to walk")
  doc = evaluate_mapping(spec, seed, cell_statistic=cell_statistic, noiseless=noiseless, egau=egau)
  if json_out:
    print_json(doc, indent=2)
    return 0
  from rich.console import Console

  console = Console()
  console.print(mapping_table(doc, len(spec.stairs())))
  if doc.get("floor", {}).get("structure_routes"):
    console.print(floor_table(doc))
  if any(t["tread_kind"] != "solid" for t in doc.get("treads", {}).values()):
    console.print(tread_table(doc))
  return 0


SCALES = {"coverage": (1.0, ""), "g_mse": (1e-4, "e-4 m²"), "e_mae": (1e-2, "cm"), "f_mae": (1e-3, "mm"),
          "f_rgh": (1e-2, "e-2")}
"""Unit each table column is printed in: (scale, unit label)."""
TITLES = {"coverage": "cover", "g_mse": "G-MSE", "e_mae": "E-MAE", "f_mae": "F-MAE", "f_rgh": "F-Rgh"}


def mapping_table(doc: dict, flights: int):
  """The per-direction table: one row per map (rolling map, baseline, and EGAU on the rolling map's valid
  cells when it ran) under each direction; fits 80 columns (no vertical rules, units under the metric names)."""
  from rich import box
  from rich.table import Table

  tag = ", noiseless sensing" if doc.get("noiseless") else ""
  egau = any("egau_on_raw_valid" in r for r in doc["per_direction"].values())
  table = Table(title=f"eval mapping: {doc['terrain']} ({flights} flights{tag})", box=box.SIMPLE_HEAD, pad_edge=False,
                caption="valid cells of the last segment of each walk" + (
                  " (EGAU: the rolling map's valid cells)" if egau else "") + "; '-': no such cells")
  table.add_column("direction", no_wrap=True)
  table.add_column("map", no_wrap=True)
  table.add_column("frames", justify="right", no_wrap=True)
  for k in KEYS:
    table.add_column(f"{TITLES[k]}\n{SCALES[k][1]}".rstrip(), justify="right", no_wrap=True)
  maps = (("rolling_map", "rolling"), ("baseline", "baseline")) + ((("egau_on_raw_valid", "EGAU"),) if egau else ())
  for d, r in doc["per_direction"].items():
    for m, label in maps:
      vals = r.get(m, {})
      cells = [_cell(vals.get(k), SCALES[k][0]) for k in KEYS]
      table.add_row(d if m == "rolling_map" else "", label, str(r["frames"]) if m == "rolling_map" else "", *cells)
  return table


def _cell(v, scale: float) -> str:
  return "-" if v is None or not np.isfinite(v) else f"{v / scale:.2f}"


def floor_table(doc: dict):
  """Floor cells under / beside each structure: share above 0.5 m (%) and floor std (cm) per map."""
  from rich import box
  from rich.table import Table

  table = Table(title=f"floor cells along the structure routes: {doc['terrain']}", box=box.SIMPLE_HEAD,
                pad_edge=False, caption=f"> {ABOVE_FLOOR} m: share of valid floor cells reading more than "
                f"{ABOVE_FLOOR} m above the truth; clear: of those no post or leg stands on")
  for col in ("route", "map", "> 0.5 m\n%", "clear\n%", "std\ncm", "bias\ncm"):
    table.add_column(col, justify="left" if col in ("route", "map") else "right", no_wrap=True)
  rows = dict(doc["floor"]["structure_routes"], all_routes=doc["floor"]["all_routes"])
  for key, r in rows.items():
    for i, m in enumerate(x for x in MAPS if x in r):
      v = r[m]
      table.add_row(key if i == 0 else "", m, _cell(v["share_above_0_5m"], 1e-2),
                    _cell(v["clear_share_above_0_5m"], 1e-2), _cell(v["floor_std"], 1e-2), _cell(v["floor_bias"], 1e-2))
  return table


def tread_table(doc: dict):
  """Each open or grated tread's true height and mean map - truth (cm) per map."""
  from rich import box
  from rich.table import Table

  table = Table(title=f"treads: {doc['terrain']}", box=box.SIMPLE_HEAD, pad_edge=False,
                caption="mean map - truth on cells wholly on the tread; the target: within 4 cm")
  table.add_column("flight", no_wrap=True)
  table.add_column("tread", justify="right")
  table.add_column("true\nm", justify="right")
  for m in MAPS:
    table.add_column(f"{m}\ncm", justify="right", no_wrap=True)
  for name, fl in doc["treads"].items():
    if fl["tread_kind"] == "solid":
      continue
    for t in fl["treads"]:
      table.add_row(f"{name} ({fl['tread_kind']})" if t["index"] == 0 else "", str(t["index"]),
                    f"{t['true_height']:.2f}", *[_cell(t.get(m, {}).get("mean_error"), 1e-2) for m in MAPS])
  return table
