"""`omnistair eval mapping`: rolling map vs probabilistic baseline, per walking direction."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np

from omnistair.cli.flags import JsonFlag
from omnistair.cli.output import print_json
from omnistair.errors import InputFileError

DIRECTIONS = ("forward_up", "forward_down", "backward_up", "backward_down", "lateral_up", "lateral_down",
              "in_place_landing")
KEYS = ("coverage", "g_mse", "e_mae", "f_mae", "f_rgh")


def evaluate_mapping(spec, seed: int = 0, warmup: float = 1.5, speed: float = 0.6, lateral_speed: float = 0.5,
                     cell_statistic: str = "level", noiseless: bool = False):
  """Walk every stairs feature in every direction; returns the JSON document (see `main`).

  Only the last segment of each route is scored (the walk itself, or the stepping in place after
  walking onto the landing); the segments before it populate the map as an approach would.
  """
  from omnistair.perception.rolling_map import RollingMapCfg
  from omnistair.sim.courses import stairs_traversals
  from omnistair.sim.evaluation import MapAccumulator
  from omnistair.sim.motion import Route, Segment
  from omnistair.sim.pipeline import MappingSim, PipelineCfg, noiseless_sensing

  doc = {"terrain": spec.name, "seed": seed, "cell_statistic": cell_statistic, "noiseless": noiseless,
         "speed": speed, "lateral_speed": lateral_speed, "routes": {}, "per_direction": {}}
  lidar_cfg, odom_cfg = noiseless_sensing() if noiseless else (None, None)
  per_dir: dict[str, MapAccumulator] = {d: MapAccumulator() for d in DIRECTIONS}
  for fi, flight in enumerate(spec.stairs()):
    for name, route in stairs_traversals(flight, speed, lateral_speed).items():
      # Stand still for `warmup` s first so the map is populated as it would be when walking up to the stairs.
      route = Route(route.start_xy, route.start_yaw, (Segment(warmup, gait=False, name="warmup"),) + route.segments)
      sim = MappingSim(spec, PipelineCfg(map=RollingMapCfg(cell_statistic=cell_statistic)), seed=seed + 1000 * fi,
                       lidar_cfg=lidar_cfg, odom_cfg=odom_cfg)
      acc = MapAccumulator()
      last = len(route.segments) - 1
      for step in sim.run(route):
        if step.segment != last:
          continue
        acc.add_step(step)
        per_dir[name].add_step(step)
      doc["routes"][f"stairs{fi}/{name}"] = acc.result()
  for d, acc in per_dir.items():
    doc["per_direction"][d] = acc.result()
  return doc


def main(terrain_spec: Path | None = None, seed: int = 0, cell_statistic: Literal["level", "median", "max"] = "level",
         noiseless: bool = False, json_out: JsonFlag = False) -> int:
  """Coverage and error (G-MSE, E-MAE, F-MAE, F-Rgh on valid cells) of both maps per direction.

  Every stairs feature of the spec is walked along its centre line forward, backward and sideways,
  up and down (0.6 m/s; 0.5 m/s sideways), plus stepping in place on its landing.

  JSON keys: ``per_direction.<direction>.{frames, rolling_map, baseline}.{coverage, g_mse, e_mae,
  f_mae, f_rgh}`` (SI units: m^2, m, m, m/m) and the same per flight under ``routes``.

  Args:
    terrain_spec: YAML/JSON course (default: the built-in demo course).
    seed: simulation seed.
    cell_statistic: rolling-map cell statistic (see docs/perception.md).
    noiseless: no range noise and perfect odometry (ray drop and occlusion kept), to measure the
      error the 2.5D rasterization alone leaves (riser faces inside edge cells).
    json_out: print JSON instead of a table.
  """
  from omnistair.sim.courses import demo_course
  from omnistair.terrain.spec import load_terrain

  spec = demo_course() if terrain_spec is None else load_terrain(terrain_spec)
  if not spec.stairs():
    raise InputFileError(f"{terrain_spec}: the terrain {spec.name!r} has no stairs feature to walk")
  doc = evaluate_mapping(spec, seed, cell_statistic=cell_statistic, noiseless=noiseless)
  if json_out:
    print_json(doc, indent=2)
    return 0
  from rich.console import Console

  Console().print(mapping_table(doc, len(spec.stairs())))
  return 0


SCALES = {"coverage": (1.0, ""), "g_mse": (1e-4, "e-4 m²"), "e_mae": (1e-2, "cm"), "f_mae": (1e-3, "mm"),
          "f_rgh": (1e-2, "e-2")}
"""Unit each table column is printed in: (scale, unit label)."""
TITLES = {"coverage": "cover", "g_mse": "G-MSE", "e_mae": "E-MAE", "f_mae": "F-MAE", "f_rgh": "F-Rgh"}


def mapping_table(doc: dict, flights: int):
  """The per-direction table: one row per map (rolling map, baseline) under each direction; fits 80
  columns (no vertical rules, units under the metric names)."""
  from rich import box
  from rich.table import Table

  tag = ", noiseless sensing" if doc.get("noiseless") else ""
  table = Table(title=f"eval mapping: {doc['terrain']} ({flights} flights{tag})", box=box.SIMPLE_HEAD, pad_edge=False,
                caption="valid cells of the last segment of each walk; '-': no such cells")
  table.add_column("direction", no_wrap=True)
  table.add_column("map", no_wrap=True)
  table.add_column("frames", justify="right", no_wrap=True)
  for k in KEYS:
    table.add_column(f"{TITLES[k]}\n{SCALES[k][1]}".rstrip(), justify="right", no_wrap=True)
  for d, r in doc["per_direction"].items():
    for m, label in (("rolling_map", "rolling"), ("baseline", "baseline")):
      vals = r.get(m, {})
      cells = [_cell(vals.get(k), SCALES[k][0]) for k in KEYS]
      table.add_row(d if m == "rolling_map" else "", label, str(r["frames"]) if m == "rolling_map" else "", *cells)
  return table


def _cell(v, scale: float) -> str:
  return "-" if v is None or not np.isfinite(v) else f"{v / scale:.2f}"
