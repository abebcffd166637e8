"""Fixtures shared by the test layers."""

import pytest

from omnistair.recon.generate import GenerateConfig, generate_dataset


@pytest.fixture(scope="session")
def synthetic_data(tmp_path_factory):
  """A small dataset from the synthetic stand-in (exact heights + holes), for plumbing tests."""
  out = tmp_path_factory.mktemp("synthetic_data")
  generate_dataset(GenerateConfig(out=str(out), frames=200, frames_per_terrain=20, heldout_frames=40,
                                  shard_frames=64, workers=1, source="synthetic", seed=5), progress=False)
  return out
