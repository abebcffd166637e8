"""Cell-input diagnostics: the tie-aware AUC and the separation of a hand-made step."""

import numpy as np
import pytest

from omnistair.grid import GRID
from omnistair.recon.cell_diagnostics import auc, cell_input_separation
from omnistair.recon.dataset import FrameArrays


def test_auc_counts_ties_half():
  assert auc(np.array([1.0, 2.0]), np.array([0.0, 1.0])) == pytest.approx(0.875)  # (1 + 1 + 1 + 0.5) / 4
  assert auc(np.ones(3), np.ones(5)) == pytest.approx(0.5)
  assert auc(np.zeros(2), np.ones(2)) == 0.0 and np.isnan(auc(np.zeros(0), np.ones(2)))


def _step_frame():
  """A 0.15 m step up at x = 0 (ahead of the robot), every cell measured; the raw map reads the
  lower-side row just before the riser on the upper tread, and that row's rear (downhill) quadrants
  hold no points; every other cell has all four quadrants seen at its height."""
  nx, ny = GRID.shape
  x = GRID.x_centers()
  gt = np.where(x > 0, 0.15, 0.0)[:, None] * np.ones((1, ny))
  raw = gt.copy()
  row = int(np.flatnonzero(x < 0)[-1])  # the last lower row
  raw[row] = 0.15
  sub = np.zeros(GRID.shape + (2, 2, 2), np.float32)
  sub[..., 1] = 1.0
  sub[row, :, 0, :, 1] = 0.0  # rear quadrants empty
  fr = FrameArrays(raw[None].astype(np.float32), np.zeros((1, nx, ny), bool), gt[None].astype(np.float32),
                   np.zeros((1, nx, ny), bool), np.zeros(1, np.int32), np.zeros(1, np.float32),
                   height_range=np.zeros((1, nx, ny), np.float32), sub_cells=sub[None])
  return fr, row


def test_empty_downhill_quadrants_single_out_the_lower_row_read_high():
  fr, row = _step_frame()
  res = cell_input_separation(fr)
  assert res["wrong_lower"] == GRID.ny  # the whole row reads 0.15 m high
  assert res["right_upper"] > 0
  assert res["auc"]["sub_cells"] == 1.0  # its downhill quadrants are empty, no upper cell's are
  assert res["auc"]["height_range"] == 0.5  # all zeros: chance
  assert "cell_offset" not in res["auc"]  # the data has none
  flat = res["flat_empty_quadrants"]
  assert flat[0] == 1.0 and sum(flat) == pytest.approx(1.0)  # flat cells have all quadrants seen
  fr.sub_cells[0, row, :, 0, :, 1] = 1.0  # quadrants seen: no signal left
  assert cell_input_separation(fr)["auc"]["sub_cells"] == 0.5



def test_the_off_centre_rule_takes_the_lower_row_read_high_as_unmeasured():
  fr, row = _step_frame()
  assert "off_centre" not in cell_input_separation(fr, 0.25)  # no cell_offset in the data
  fr.cell_offset = np.zeros(fr.raw.shape + (2,), np.float32)
  fr.cell_offset[0, row, :, 0] = 0.4  # its returns lie at its front (upper) side, beside the step
  res = cell_input_separation(fr, 0.25)
  assert res["auc"]["cell_offset"] == 1.0
  o = res["off_centre"]
  assert o["wrong_lower"] == 1.0 and o["right_upper"] == 0.0 and o["flat"] == 0.0
  assert o["measured"] == pytest.approx(1 / GRID.nx)  # one row of the map
  fr.invalid[0, row - 1] = True  # the lower tread behind the row unseen: no step left in its neighbourhood
  assert cell_input_separation(fr, 0.25)["off_centre"]["wrong_lower"] == 1.0  # beside holes
  assert cell_input_separation(fr, 0.25, beside_holes=False)["off_centre"]["wrong_lower"] == 0.0


def test_a_cell_above_the_rays_that_passed_over_it_scores_high():
  fr, row = _step_frame()
  assert "above_ceiling" not in cell_input_separation(fr, None, ceiling_margin=0.03)  # no ray_ceiling in the data
  # rays 0.10 m above every cell's ground truth, but over the rear quadrants of the row read high they
  # passed at 0.05 m: 0.10 m below its reading
  ceil = np.broadcast_to(fr.gt[..., None, None] + 0.10, fr.gt.shape + (2, 2)).astype(np.float32).copy()
  ceil[0, row, :, 0, :] = 0.05
  fr.ray_ceiling = ceil
  res = cell_input_separation(fr, None, ceiling_margin=0.03)
  assert res["auc"]["ray_ceiling"] == 1.0
  a = res["above_ceiling"]
  assert a["wrong_lower"] == 1.0 and a["right_upper"] == 0.0 and a["flat"] == 0.0
  assert a["measured"] == pytest.approx(1 / GRID.nx)
  assert cell_input_separation(fr, None, ceiling_margin=0.12)["above_ceiling"]["wrong_lower"] == 0.0


def test_recon_cells_command(synthetic_data, tmp_path, capsys):
  from omnistair.cli.main import main

  assert main(["recon", "cells", "--data", str(tmp_path / "none")]) == 2
  assert "no dataset here" in capsys.readouterr().err
  assert main(["recon", "cells", "--data", str(synthetic_data), "--split", "val"]) == 0
  assert "measured lower edge cells read > 5 cm high" in capsys.readouterr().out


def test_recon_cells_command_says_which_rule(monkeypatch, capsys):
  import omnistair.recon.dataset as dataset
  from omnistair.cli.main import main

  fr, row = _step_frame()
  fr.cell_offset = np.zeros(fr.raw.shape + (2,), np.float32)
  fr.cell_offset[0, row, :, 0] = 0.4
  fr.invalid[0, row - 1] = True  # only holes beside the row read high
  monkeypatch.setattr(dataset, "load_splits", lambda data, split: fr)
  assert main(["recon", "cells", "--data", "x", "--no-off-centre-beside-holes"]) == 0
  assert "--max-cell-offset 0.25 --no-off-centre-beside-holes takes as unmeasured: 0.000 of the lower" in \
    capsys.readouterr().out
  assert main(["recon", "cells", "--data", "x"]) == 0
  out = capsys.readouterr().out
  assert "--max-cell-offset 0.25 takes as unmeasured: 1.000 of the lower" in out and "--ceiling-margin" not in out
  fr.ray_ceiling = np.full(fr.raw.shape + (2, 2), 0.05, np.float32)  # rays 10 cm under the row read high
  assert main(["recon", "cells", "--data", "x"]) == 0
  out = capsys.readouterr().out
  assert "--ceiling-margin 0.03 marks: 1.000 of the lower" in out
  assert "--max-cell-offset 0.25 or --ceiling-margin 0.03 picks: 1.000 of the lower" in out
