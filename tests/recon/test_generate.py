"""Dataset generation plumbing (shards, splits, determinism, processes) with the synthetic stand-in."""

import hashlib
from pathlib import Path

import numpy as np
import pytest

from omnistair.perception.metrics import edge_flat_masks
from omnistair.perception.rolling_map import RollingMapCfg
from omnistair.recon.dataset import DatasetError, dataset_dirs, load_split, read_meta, read_shard
from omnistair.recon.generate import GenerateConfig, generate_dataset, plan_terrains, split_of


def _digest(d: Path) -> dict[str, str]:
  return {str(p.relative_to(d)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(d.rglob("*.npz"))}


def _cfg(out, **kw) -> GenerateConfig:
  base = dict(out=str(out), frames=100, frames_per_terrain=10, shard_frames=25, workers=1, source="synthetic",
              heldout_frames=20)
  base.update(kw)
  return GenerateConfig(**base)


def test_splits_are_by_terrain_and_cover_all_frames(tmp_path):
  meta = generate_dataset(_cfg(tmp_path), progress=False)
  assert [split_of(k) for k in range(10)] == ["train"] * 8 + ["val", "test"]
  assert meta["splits"]["train"]["frames"] == 80 and meta["splits"]["val"]["frames"] == 10
  assert meta["splits"]["test"]["frames"] == 10 and meta["splits"]["heldout"]["frames"] == 20
  seen = {}
  for split in ("train", "val", "test", "heldout"):
    fr = load_split(tmp_path, split)
    assert len(fr) == meta["splits"][split]["frames"]
    for k in np.unique(fr.terrain):
      assert meta["terrains"][k]["split"] == split
      assert seen.setdefault(int(k), split) == split
    assert (fr.raw[fr.invalid] == 0).all()
    assert (fr.edge == edge_flat_masks(fr.gt)[0]).all()
  held = {meta["terrains"][k]["family"] for k in np.unique(load_split(tmp_path, "heldout").terrain)}
  assert held <= {"narrow_stairs_up", "narrow_stairs_down"}
  assert len(read_shard(tmp_path / meta["splits"]["train"]["shards"][0])) == 25


def test_same_seed_gives_identical_files_and_processes_do_not_change_them(tmp_path):
  generate_dataset(_cfg(tmp_path / "a", seed=3), progress=False)
  generate_dataset(_cfg(tmp_path / "b", seed=3, workers=2), progress=False)
  generate_dataset(_cfg(tmp_path / "c", seed=4), progress=False)
  assert _digest(tmp_path / "a") == _digest(tmp_path / "b")
  assert (tmp_path / "a" / "meta.json").read_text() == (tmp_path / "b" / "meta.json").read_text()
  assert _digest(tmp_path / "a") != _digest(tmp_path / "c")


def test_plan_is_deterministic_and_families_vary():
  a = plan_terrains(GenerateConfig(out="x", frames=2000, frames_per_terrain=10, seed=1))
  b = plan_terrains(GenerateConfig(out="x", frames=2000, frames_per_terrain=10, seed=1))
  assert a == b
  fams = {j.family for j in a if j.split != "heldout"}
  assert fams == {"stairs_up", "stairs_down", "slope_up", "slope_down", "flat", "mixed"}
  for j in a:
    if j.split == "heldout":
      st = j.spec["features"][0]
      assert st["treads"][0] == pytest.approx(0.20) and 0.18 <= abs(st["risers"][0]) <= 0.23


def test_custom_terrain_spec_file(tmp_path):
  spec = tmp_path / "t.json"
  spec.write_text('{"features": [{"type": "box", "center": [0.3, 0.0], "size": [0.4, 2.0], "height": 0.15}]}')
  meta = generate_dataset(_cfg(tmp_path / "d", terrain_spec=str(spec), frames=20), progress=False)
  assert {t["family"] for t in meta["terrains"]} == {"custom"} and meta["splits"]["heldout"]["frames"] == 0


def test_missing_and_corrupt_dataset_errors(tmp_path):
  with pytest.raises(DatasetError, match="no dataset"):
    read_meta(tmp_path)
  bad = tmp_path / "bad.npz"
  bad.write_bytes(b"not a zip")
  with pytest.raises(DatasetError, match="not a readable shard"):
    read_shard(bad)


def test_pipeline_source_uses_and_records_the_cell_statistic(tmp_path):
  from omnistair.recon.generate import TerrainJob, run_job
  from omnistair.terrain.curriculum import make_stairs, CurriculumTerrainCfg
  from omnistair.terrain.spec import TerrainSpec
  from omnistair.terrain.spec_file import terrain_to_dict

  spec = terrain_to_dict(TerrainSpec((make_stairs(0.15, 0.3, False, CurriculumTerrainCfg()),), name="up"))
  job = TerrainJob(0, "train", "stairs_up", 5, 7, 3, spec)
  med = run_job(job, "pipeline", True, "median")
  lev = run_job(job, "pipeline", True, "level")
  assert (med.invalid == lev.invalid).all() and (med.gt == lev.gt).all()  # same route, same cells
  # the rolling map's cell offsets come along: 0 in invalid cells, within half a cell elsewhere
  assert lev.cell_offset.shape == lev.raw.shape + (2,) and (lev.cell_offset[lev.invalid] == 0).all()
  assert np.abs(lev.cell_offset).max() <= 0.5 and np.abs(lev.cell_offset[~lev.invalid]).max() > 0
  assert not np.array_equal(med.raw, lev.raw)  # cells crossed by a riser read differently
  assert _cfg(tmp_path, source="pipeline", cell_statistic="level").resolved_cell_statistic() == "level"
  assert _cfg(tmp_path, source="pipeline").resolved_cell_statistic() == RollingMapCfg.cell_statistic
  assert _cfg(tmp_path).resolved_cell_statistic() is None  # synthetic frames have no map
  with pytest.raises(ValueError, match="cell_statistic"):
    _cfg(tmp_path, source="pipeline", cell_statistic="mean").resolved_cell_statistic()


def test_walk_in_is_the_default_and_recorded(tmp_path):
  from omnistair.recon.generate import TerrainJob, run_job
  from omnistair.terrain.spec import TerrainSpec
  from omnistair.terrain.spec_file import terrain_to_dict

  meta = generate_dataset(_cfg(tmp_path / "d", frames=10), progress=False)
  assert meta["config"]["walk_in"] is True
  job = TerrainJob(0, "train", "flat", 0, 0, 1, terrain_to_dict(TerrainSpec((), name="flat")))
  cold, warm = run_job(job, "pipeline", True, "level", False), run_job(job, "pipeline", True, "level", True)
  # motion seed 0 on a flat floor: a cold start sees nothing yet, the walk-in has mapped the floor
  assert (~cold.invalid).mean() < 0.05 and (~warm.invalid).mean() > 0.5


def test_a_longer_walk_in_fills_the_map_and_is_recorded(tmp_path):
  from omnistair.recon.generate import TerrainJob, run_job
  from omnistair.terrain.spec import TerrainSpec
  from omnistair.terrain.spec_file import terrain_to_dict

  # flat floor, motion seed 1: after a 2.5 s walk the part of the map behind the walk's start was
  # never in the Mid-360's view (its blind disc covers the whole map); after 8 s all of it was
  job = TerrainJob(0, "train", "flat", 0, 1, 1, terrain_to_dict(TerrainSpec((), name="flat")))
  short, long = (run_job(job, "pipeline", True, "level", True, w) for w in (2.5, 8.0))
  assert (~short.invalid).mean() < 0.5 and (~long.invalid).mean() == 1.0
  assert np.allclose(long.raw, long.gt, atol=0.03)  # a floor is read as a floor
  assert generate_dataset(_cfg(tmp_path / "d", frames=10, warmup=8.0), progress=False)["config"]["warmup"] == 8.0
  assert GenerateConfig(out="x").resolved_warmup() == 8.0  # walk-ins reach the steady state by default
  assert GenerateConfig(out="x", walk_in=False).resolved_warmup() == 2.5  # cold starts as before
  for bad in (0.0, -1.0, float("nan")):
    with pytest.raises(ValueError, match="warmup must be a positive"):
      plan_terrains(_cfg(tmp_path, warmup=bad))


def test_several_datasets_concatenate_for_training(synthetic_data):
  from omnistair.recon.dataset import load_split, load_splits

  one = load_split(synthetic_data, "train")
  two = load_splits(f"{synthetic_data}, {synthetic_data}", "train")
  assert len(two) == 2 * len(one)
  np.testing.assert_array_equal(two.raw[len(one):], one.raw)
  half = load_splits(f"{synthetic_data},{synthetic_data}", "train", max_frames=10)
  assert len(half) == 10 and np.array_equal(half.raw[5:], one.raw[:5])  # 5 frames from each
  with pytest.raises(DatasetError, match="no dataset directory"):
    load_splits(" , ", "train")


def test_a_dataset_list_is_split_on_commas_and_blanks_dropped():
  assert dataset_dirs(" data/a, ,data/b ") == ["data/a", "data/b"]
  assert dataset_dirs("data/a") == ["data/a"]
  assert dataset_dirs(" , ") == []  # load_splits turns this into a DatasetError (tested above)


def test_chosen_splits_alone_are_the_same_frames_as_in_the_full_dataset(tmp_path):
  full = generate_dataset(_cfg(tmp_path / "full"), progress=False)
  part = generate_dataset(_cfg(tmp_path / "part", splits=("test", "heldout")), progress=False)
  assert part["splits"]["train"]["frames"] == 0 and part["splits"]["val"]["frames"] == 0
  assert part["terrains"] == full["terrains"]  # the plan is unchanged, so families map as before
  for split in ("test", "heldout"):
    a, b = load_split(tmp_path / "full", split), load_split(tmp_path / "part", split)
    assert len(a) == full["splits"][split]["frames"] > 0
    for x, y in zip((a.raw, a.invalid, a.gt, a.terrain), (b.raw, b.invalid, b.gt, b.terrain)):
      assert np.array_equal(x, y)
  for bad in ((), ("test", "tset")):
    with pytest.raises(ValueError, match="splits must be a non-empty subset"):
      _cfg(tmp_path, splits=bad)


@pytest.mark.slow
def test_noiseless_sensing_reads_a_floor_exactly(tmp_path):
  from omnistair.recon.generate import TerrainJob, run_job
  from omnistair.terrain.spec import TerrainSpec
  from omnistair.terrain.spec_file import terrain_to_dict

  # flat floor, motion seed 1, 8 s walk-in (the whole map measured): with range noise and drift the
  # floor reads within a few cm; with a perfect sensor and pose it reads exactly
  job = TerrainJob(0, "train", "flat", 0, 1, 1, terrain_to_dict(TerrainSpec((), name="flat")))
  noisy, exact = (run_job(job, "pipeline", True, "level", True, 8.0, q) for q in (False, True))
  assert (~exact.invalid).mean() == 1.0 and (exact.gt == noisy.gt).all()
  assert np.abs(exact.raw - exact.gt).max() < 1e-4 < np.abs(noisy.raw - noisy.gt).max()
  with pytest.raises(ValueError, match="noiseless needs the pipeline source"):
    _cfg(tmp_path, noiseless=True)


def test_shards_keep_the_cell_offset_when_every_part_has_it_and_ignore_other_arrays(tmp_path):
  from omnistair.recon.dataset import FrameArrays, write_npz_deterministic, write_shard

  generate_dataset(_cfg(tmp_path / "d", frames=20), progress=False)
  fr = load_split(tmp_path / "d", "train")
  assert fr.cell_offset is None  # the synthetic source has no map
  off = np.zeros(fr.raw.shape + (2,), np.float32)
  off[..., 1] = np.where(fr.invalid, 0.0, -0.25)
  with_offset = FrameArrays(fr.raw, fr.invalid, fr.gt, fr.edge, fr.terrain, fr.t, off)
  write_shard(tmp_path / "o.npz", with_offset)
  back = read_shard(tmp_path / "o.npz")
  assert np.array_equal(back.cell_offset, off) and np.array_equal(back.subset(np.arange(3)).cell_offset, off[:3])
  assert set(back.cell_inputs()) == {"cell_offset"} and read_shard(tmp_path / "o.npz", ()).cell_inputs() == {}
  assert np.array_equal(FrameArrays.concat([with_offset, with_offset]).cell_offset, np.concatenate([off, off]))
  assert FrameArrays.concat([with_offset, fr]).cell_offset is None  # not every part has it
  arrays = {f: getattr(with_offset, f) for f in ("raw", "invalid", "gt", "edge", "terrain", "t", "cell_offset")}
  write_npz_deterministic(tmp_path / "more.npz", {**arrays, "height_range": np.zeros(fr.raw.shape, np.float32)})
  assert np.array_equal(read_shard(tmp_path / "more.npz").cell_offset, off)  # an array it does not know: not read
  write_shard(tmp_path / "bad.npz", FrameArrays(fr.raw, fr.invalid, fr.gt, fr.edge, fr.terrain, fr.t, off[..., 0]))
  with pytest.raises(DatasetError, match=r"cell_offset must have shape \(\d+, 28, 20, 2\)"):
    read_shard(tmp_path / "bad.npz")
