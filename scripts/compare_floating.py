#!/usr/bin/env python
"""Cells the floating-surface rule changes (``RollingMapCfg.floating_step``), per walking direction.

Walks every ``stairs_traversals`` route of a course's first flight through ``MappingSim`` (default
rolling map) and, every ``--every``-th control step, extracts the same snapshot again with
``floating_step=None``; prints, per route, the frames, the valid cells whose height differs and how
many of those are further from the ground truth with the rule (docs/experiments/2026-12-18-5-top-statistic.md).

  scripts/compare_floating.py [--course omnistair/terrain/courses/grated_stairs.yaml] [--every 5]
"""

from __future__ import annotations

import argparse

import numpy as np

from omnistair.perception.rolling_map import RollingMap, RollingMapCfg
from omnistair.sim.courses import stairs_traversals
from omnistair.sim.pipeline import MappingSim, PipelineCfg
from omnistair.terrain.spec_file import load_terrain


def main() -> None:
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("--course", default="omnistair/terrain/courses/grated_stairs.yaml")
  ap.add_argument("--every", type=int, default=5)
  ap.add_argument("--seed", type=int, default=0)
  args = ap.parse_args()
  spec = load_terrain(args.course)
  for name, route in stairs_traversals(spec.stairs()[0], 0.6, 0.5).items():
    sim = MappingSim(spec, PipelineCfg(with_baseline=False), seed=args.seed)
    without = RollingMap(RollingMapCfg(floating_step=None))
    frames = changed = worse = 0
    for st in sim.run(route, every=args.every):
      without._snapshot = sim.map.snapshot  # the same points, extracted without the rule
      a, b = st.local, without.extract(st.frame_est, st.t, st.est_pos)
      d = ~a.invalid & (np.abs(a.height - b.height) > 1e-4)
      frames += 1
      changed += int(d.sum())
      worse += int((d & (np.abs(a.height - st.gt) > np.abs(b.height - st.gt))).sum())
    print(f"{name}: {frames} frames, {changed} cells changed, {worse} of them further from the truth")


if __name__ == "__main__":
  main()
