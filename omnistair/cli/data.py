"""`omnistair data generate`: reconstruction training data from the real simulated pipeline."""

from __future__ import annotations

from omnistair.cli.output import dumps
from omnistair.errors import UsageError


def generate(out: str, frames: int = 20000, seed: int = 0, terrain_spec: str | None = None,
             frames_per_terrain: int = 40, heldout_frames: int | None = None, shard_frames: int = 2000,
             workers: int = 2, cell_statistic: str | None = None, walk_in: bool = True,
             warmup: float | None = None, noiseless: bool = False, structures: bool = False,
             splits: str | None = None, progress: bool = True) -> int:
  """Curriculum terrains x random omnidirectional motion -> Mid-360 simulation -> rolling map.

  Args:
    out: output directory (meta.json + <split>/shard_*.npz).
    frames: frames of the train, val and test splits together (split 8:1:1 by terrain).
    seed: dataset seed; the same seed and flags give byte-identical shards.
    terrain_spec: a terrain spec file (YAML/JSON) used for every terrain instead of the curriculum.
    frames_per_terrain: frames per terrain (one motion route each, 0.1 s apart).
    heldout_frames: frames of the held-out narrow-stairs families (default frames / 10; 0 skips).
    shard_frames: frames per shard file.
    workers: generator processes.
    cell_statistic: rolling-map cell statistic, top | level | median | max (default: the runtime's, top).
    walk_in: warm up with a walk into each spawn pose (steady-state maps); --no-walk-in gives cold
      starts, the robot appearing on the terrain with an empty map.
    warmup: seconds simulated before the first recorded frame, with --walk-in the walk's length
      (default: 8 with --walk-in, the steady-state map of a robot that has been walking; 2.5 for
      cold starts). A 2.5 s walk-in leaves about a third of the map unseen.
    noiseless: no range noise and a perfect pose (ray drop and occlusion kept), to measure what the
      rasterization and the sensor's view alone leave.
    structures: add random open / grated treads, ceilings, door frames, tables, handrails and
      overhead flights to the curriculum terrains (off: the recipe of the datasets made before them).
    splits: generate only these splits, e.g. test,heldout (default: all); the terrains, routes and
      frames are those of the same splits of the full dataset.
    progress: show a progress bar.
  """
  from omnistair.cli.flags import comma_list
  from omnistair.recon.generate import GenerateConfig, generate_dataset

  try:
    cfg = GenerateConfig(out=out, frames=frames, seed=seed, frames_per_terrain=frames_per_terrain,
                         heldout_frames=heldout_frames, terrain_spec=terrain_spec, shard_frames=shard_frames,
                         workers=workers, source="pipeline", cell_statistic=cell_statistic,
                         walk_in=walk_in, warmup=warmup, noiseless=noiseless, structures=structures,
                         splits=None if splits is None else comma_list(splits))
    cfg.resolved_cell_statistic()
  except ValueError as e:
    raise UsageError(str(e)) from e
  meta = generate_dataset(cfg, progress=progress)
  total = sum(s["frames"] for s in meta["splits"].values())
  print(dumps({s: {"frames": d["frames"], "terrains": d["terrains"]} for s, d in meta["splits"].items()}))
  print(f"{total} frames in {meta['wall_s']:.1f} s: {meta['frames_per_s']:.1f} frames/s -> {out}")
  return 0
