"""Mid-360 cast time on the shipped structure and grated-stairs courses vs the bench's stair scene.

``python scripts/bench_lidar_structures.py [--frames N]`` prints one JSON document: per scene, the
output of :func:`omnistair.sim.lidar.bench_lidar` (``ms_median``, ``raycast_ms_median``, ``geoms``, ...)
and the machine it ran on. A grating is one box per bearing bar, so it adds hundreds of geoms.
"""

from __future__ import annotations

import argparse
import json

from omnistair.machine import machine_info
from omnistair.sim.courses import COURSES_DIR
from omnistair.sim.lidar import bench_lidar, default_bench_terrain
from omnistair.terrain.spec_file import load_terrain


def main() -> None:
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("--frames", type=int, default=50)
  args = ap.parse_args()
  scenes = {"bench_stairs": default_bench_terrain(), "hall": load_terrain(COURSES_DIR / "hall.yaml"),
            "grated_stairs": load_terrain(COURSES_DIR / "grated_stairs.yaml")}
  out = {"machine": machine_info(), "scenes": {}}
  for name, spec in scenes.items():
    r = bench_lidar(args.frames, terrain=spec)
    out["scenes"][name] = {k: r[k] for k in ("geoms", "ms_median", "cpu_ms_median", "raycast_ms_median",
                                             "returns_per_frame", "realtime_factor")}
  print(json.dumps(out, indent=1))


if __name__ == "__main__":
  main()
