"""docs/img comes from the shipped model: every figure records the SHA-256 of the model that made it
(`make figures` regenerates them), and it is the one in omnistair/assets."""

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from omnistair.perception.recon_onnx import SHIPPED_MODEL
from omnistair.viz import MACHINE_KEY, MODEL_KEY, MODEL_SHA256_KEY, file_sha256, model_metadata, stamp_png

ROOT = Path(__file__).resolve().parents[1]
IMG = ROOT / "docs" / "img"


def test_every_docs_figure_records_the_shipped_model():
  pngs = sorted(IMG.glob("*.png"))
  assert {"phase_05_lateral_ascent.png", "timeline.png"} <= {p.name for p in pngs}  # the README's
  sha = file_sha256(SHIPPED_MODEL)
  for p in pngs:
    text = Image.open(p).text
    assert text.get(MODEL_KEY) == SHIPPED_MODEL.name, (p.name, text.get(MODEL_KEY))
    assert text.get(MODEL_SHA256_KEY) == sha, f"{p.name} was made with another model: run `make figures`"
    assert text.get(MACHINE_KEY), p.name


def test_the_makefile_target_regenerates_every_docs_figure():
  import importlib.util

  spec = importlib.util.spec_from_file_location("figures_script", ROOT / "scripts" / "figures.py")
  mod = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(mod)
  assert set(mod.FIGURES) == {p.name for p in IMG.glob("*.png")}
  assert "scripts/figures.py" in (ROOT / "Makefile").read_text().split("\nfigures:", 1)[1].split("\n\n")[0]


def test_file_sha256_and_model_metadata(tmp_path):
  f = tmp_path / "m.onnx"
  f.write_bytes(b"abc")
  # SHA-256 of "abc" (FIPS 180-2, appendix B.1).
  assert file_sha256(f) == "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
  assert model_metadata(f) == {MODEL_KEY: "m.onnx", MODEL_SHA256_KEY: file_sha256(f)}
  assert model_metadata(None) == {MODEL_KEY: "none", MODEL_SHA256_KEY: "none"}


@pytest.mark.parametrize("through", ["savefig", "stamp"])
def test_png_metadata_round_trip_keeps_the_pixels(tmp_path, through):
  import matplotlib

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt

  meta = {MODEL_KEY: "egau.onnx", MODEL_SHA256_KEY: "0" * 64, MACHINE_KEY: "a CPU"}
  fig, ax = plt.subplots(figsize=(2, 2))
  ax.plot([0, 1], [1, 0])
  p = tmp_path / "f.png"
  fig.savefig(p, dpi=50, metadata=meta if through == "savefig" else None)
  plt.close(fig)
  before = np.asarray(Image.open(p))
  if through == "stamp":
    stamp_png(p, meta)
  im = Image.open(p)
  assert {k: im.text[k] for k in meta} == meta and "Software" in im.text
  assert np.array_equal(np.asarray(im), before)
