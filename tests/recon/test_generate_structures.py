"""Data generation with structures: reproducible, recorded, and the terrain otherwise unchanged."""

import json

import numpy as np
import pytest

from omnistair.recon.generate import GenerateConfig, generate_dataset, plan_terrains
from omnistair.recon.dataset import load_split
from omnistair.terrain.spec import is_structure
from omnistair.terrain.spec_file import parse_terrain
from omnistair.terrain.structures import STRUCTURE_PROBABILITIES, add_structures
from omnistair.terrain.curriculum import sample_terrain


def _cfg(out, **kw) -> GenerateConfig:
  base = dict(out=str(out), frames=400, frames_per_terrain=10, shard_frames=100, workers=1, source="synthetic",
              heldout_frames=40)
  base.update(kw)
  return GenerateConfig(**base)


def _walkable_without_treads(spec: dict) -> list[dict]:
  keep = ("tread_kind", "tread_thickness", "bar_width", "bar_pitch", "bar_depth")
  return [{k: v for k, v in f.items() if k not in keep} for f in spec["features"] if not is_structure(
    parse_terrain({"features": [f]}).features[0])]


def test_structures_leave_the_rest_of_the_plan_as_it_was(tmp_path):
  plain = plan_terrains(_cfg(tmp_path))
  rich = plan_terrains(_cfg(tmp_path, structures=True))
  assert plan_terrains(_cfg(tmp_path, structures=True)) == rich  # reproducible
  assert [(j.family, j.level, j.motion_seed, j.split) for j in plain] == [
    (j.family, j.level, j.motion_seed, j.split) for j in rich]
  for a, b in zip(plain, rich):
    assert _walkable_without_treads(a.spec) == _walkable_without_treads(b.spec)
  assert not any(is_structure(parse_terrain({"features": [f]}).features[0]) for j in plain for f in j.spec["features"])
  types = {(f["type"], bool(f.get("overhead")), f.get("tread_kind", "solid")) for j in rich for f in j.spec["features"]}
  # 44 terrains draw every kind at these probabilities
  assert {("slab", False, "solid"), ("door_frame", False, "solid"), ("table", False, "solid"),
          ("handrail", False, "solid"), ("stairs", False, "open"), ("stairs", False, "grated")} <= types
  assert any(t[:2] == ("stairs", True) for t in types)


def test_structures_do_not_change_the_ground_truth(tmp_path):
  meta = generate_dataset(_cfg(tmp_path / "a", frames=40, heldout_frames=0, structures=True), progress=False)
  plain = generate_dataset(_cfg(tmp_path / "b", frames=40, heldout_frames=0), progress=False)
  assert meta["config"]["structures"] is True
  assert meta["config"]["structure_probabilities"] == STRUCTURE_PROBABILITIES
  assert "structure_probabilities" not in plain["config"] and plain["config"]["structures"] is False
  recorded = json.loads((tmp_path / "a" / "meta.json").read_text())
  assert recorded["terrains"] == meta["terrains"]
  for split in ("train", "val", "test"):
    np.testing.assert_array_equal(load_split(tmp_path / "a", split).gt, load_split(tmp_path / "b", split).gt)


@pytest.mark.parametrize("family", ["stairs_up", "stairs_down", "flat", "slope_up"])
def test_added_structures_parse_without_warnings_and_round_trip(family):
  import warnings

  from omnistair.terrain.spec_file import terrain_to_dict

  for k in range(20):
    spec = add_structures(sample_terrain(family, 9, np.random.default_rng(k)), np.random.default_rng([3, k, 2]))
    with warnings.catch_warnings():
      warnings.simplefilter("error")
      assert parse_terrain(terrain_to_dict(spec)) == spec


@pytest.mark.slow
def test_the_pipeline_source_runs_a_terrain_with_structures():
  from omnistair.recon.generate import TerrainJob, run_job
  from omnistair.terrain.curriculum import CurriculumTerrainCfg, make_stairs
  from omnistair.terrain.spec import Slab, TerrainSpec
  from omnistair.terrain.spec_file import terrain_to_dict
  import dataclasses

  flight = dataclasses.replace(make_stairs(0.18, 0.3, False, CurriculumTerrainCfg()), tread_kind="grated")
  spec = TerrainSpec((flight, Slab((1.0, 0.0), (8.0, 8.0), bottom=3.0)), name="grated_under_roof")
  fr = run_job(TerrainJob(0, "train", "stairs_up", 5, 7, 3, terrain_to_dict(spec)), "pipeline", True)
  alone = run_job(TerrainJob(0, "train", "stairs_up", 5, 7, 3, terrain_to_dict(TerrainSpec((flight,), "g"))),
                  "pipeline", True)
  assert len(fr) == 3 and np.isfinite(fr.raw).all()
  np.testing.assert_array_equal(fr.gt, alone.gt)  # the roof is not ground truth; the route is the same
