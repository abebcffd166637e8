import pytest
import torch

from omnistair.errors import UserError

from omnistair.grid import NX, NY
from omnistair.recon.models import (EGAU, LateBranchUNet, NetConfig, baseline_config, build_model, count_parameters,
                                    egau_config)

PAPER_PARAMS = 2.76e6


def test_egau_has_the_papers_size_and_baseline_matches_within_10_percent():
  n_egau = count_parameters(EGAU(egau_config()))
  n_base = count_parameters(LateBranchUNet(baseline_config()))
  n_light = count_parameters(EGAU(NetConfig(model="egau_light")))
  print(f"EGAU params {n_egau}, baseline params {n_base}, light EGAU {n_light}")
  assert abs(n_egau - PAPER_PARAMS) / PAPER_PARAMS < 0.02
  assert abs(n_base - n_egau) / n_egau < 0.10


@pytest.mark.parametrize("cfg", [egau_config(8), baseline_config(8)])
def test_shapes_and_four_levels(cfg):
  model = build_model(cfg).eval()
  sizes = []
  hooks = [b.register_forward_hook(lambda m, i, o: sizes.append(tuple(o.shape[-2:]))) for b in model.encoder.blocks]
  h, e = model(torch.zeros(3, NX, NY), torch.zeros(3, NX, NY, dtype=torch.bool))
  for k in hooks:
    k.remove()
  assert h.shape == (3, NX, NY) and e.shape == (3, NX, NY)
  assert sizes == [(28, 20), (14, 10), (7, 5), (4, 3)]


def test_egau_height_stream_receives_the_edge_stream_at_every_level():
  torch.manual_seed(0)
  model = EGAU(egau_config(8)).eval()
  h = torch.randn(2, NX, NY) * 0.1
  inv = torch.rand(2, NX, NY) < 0.5
  out, _ = model(h, inv)
  out.sum().backward()
  for lvl, dec in enumerate(model.edge_decoder):
    g = dec[0].weight.grad
    assert g is not None and float(g.abs().sum()) > 0, f"edge decoder level {lvl + 1} does not reach the height output"
  for lvl, phi in enumerate(model.align):
    assert float(phi[0].weight.grad.abs().sum()) > 0, f"Phi at level {lvl + 1} unused"


def test_baseline_height_output_does_not_depend_on_the_edge_head():
  model = LateBranchUNet(baseline_config(8)).eval()
  out, _ = model(torch.randn(1, NX, NY) * 0.1, torch.zeros(1, NX, NY, dtype=torch.bool))
  out.sum().backward()
  assert all(p.grad is None or float(p.grad.abs().sum()) == 0 for p in model.edge_head.parameters())


def test_residual_input_passes_measured_cells_through_a_zero_head():
  model = EGAU(egau_config(8)).eval()
  torch.nn.init.zeros_(model.height_head.weight)
  torch.nn.init.zeros_(model.height_head.bias)
  h = torch.randn(1, NX, NY) * 0.1
  inv = torch.rand(1, NX, NY) < 0.4
  with torch.no_grad():
    out, _ = model(torch.where(inv, torch.zeros_like(h), h), inv)
    out2, _ = model(torch.where(inv, torch.full_like(h, 7.0), h), inv)
  assert torch.equal(out[~inv], h[~inv]) and float(out[inv].abs().max()) == 0.0
  # invalid cells are ignored even if they hold garbage
  assert torch.equal(out, out2)


def test_the_light_model_is_an_egau():
  assert isinstance(build_model(NetConfig(model="egau_light")), EGAU)


def test_mirroring_a_cell_offset_flips_y_and_the_offsets_y_sign():
  from omnistair.recon.models import mirror_cell_input

  off = torch.zeros(1, NX, NY, 2)
  off[0, 3, 0] = torch.tensor([0.1, 0.2])  # the rightmost cell of row 3, returns forward and left
  m = mirror_cell_input("cell_offset", off)
  assert torch.equal(m[0, 3, NY - 1], torch.tensor([0.1, -0.2])) and float(m.abs().sum()) == pytest.approx(0.3)


def test_mirroring_every_cell_array_twice_gives_it_back():
  from omnistair.perception.local_map import CELL_ARRAYS
  from omnistair.recon.models import mirror_cell_input

  g = torch.Generator().manual_seed(0)
  for name, a in CELL_ARRAYS.items():
    x = torch.rand((2, NX, NY) + a.shape, generator=g)
    m = mirror_cell_input(name, x)
    assert m.shape == x.shape and not torch.equal(m, x), name
    assert torch.equal(mirror_cell_input(name, m), x), name


def _off_centre_case():
  """Flat ground with a 0.15 m step up from row 6 and one hole at (14, 2); cells (14, 3) (beside the
  hole), (5, 5) (beside the step) and (20, 10) (open flat ground) read 0.28 cells off centre, (14, 5)
  0.2 cells."""
  h = torch.zeros(2, NX, NY)
  h[:, 6:] = 0.15
  inv = torch.zeros(2, NX, NY, dtype=torch.bool)
  inv[:, 14, 2] = True
  off = torch.zeros(2, NX, NY, 2)
  for i, j in ((14, 3), (5, 5), (20, 10)):
    off[:, i, j] = torch.tensor([0.2, 0.2])
  off[:, 14, 5] = torch.tensor([0.2, 0.0])
  want = torch.zeros(2, NX, NY, dtype=torch.bool)
  want[:, 14, 3] = want[:, 5, 5] = True
  return h, inv, off, want


def test_off_centre_cells_are_those_beside_a_hole_or_a_step():
  from omnistair.recon.models import off_centre_cells

  h, inv, off, want = _off_centre_case()
  assert torch.equal(off_centre_cells(h, inv, off, 0.25), want)
  assert not off_centre_cells(h, inv, off, 0.3).any()  # 0.28 cells is within 0.3
  assert not off_centre_cells(h, inv | want, off, 0.25).any()  # only measured cells


@pytest.mark.parametrize("make", [egau_config, baseline_config])
def test_with_off_centre_input_the_rule_marks_cells_in_a_third_channel_and_keeps_their_heights(make):
  model = build_model(make(8, max_cell_offset=0.25, off_centre_input=True)).eval()
  assert model.cfg.runtime_inputs == ("cell_offset",) and model.encoder.blocks[0][0].in_channels == 3
  h, inv, off, want = _off_centre_case()
  x, measured = model._inputs(h, inv, {"cell_offset": off})  # [B, 3, NX, NY]
  assert torch.equal(x[:, 2], want.float()) and torch.equal(x[:, 1], inv.float())
  assert torch.equal(measured, h * ~inv) and x[0, 0, 5, 5] == 0.0 and x[0, 0, 14, 3] == 0.15 / model.cfg.height_scale


@pytest.mark.parametrize("make", [egau_config, baseline_config])
def test_a_network_with_max_cell_offset_fills_off_centre_cells_like_holes(make):
  model = build_model(make(8, max_cell_offset=0.25)).eval()
  assert model.cfg.runtime_inputs == ("cell_offset",) and model.encoder.blocks[0][0].in_channels == 2
  h, inv, off, far = _off_centre_case()
  h = h + torch.randn(2, NX, NY) * 0.001
  with torch.no_grad():
    a = model(h, inv, {"cell_offset": off})
    b = model(h, inv | far, {"cell_offset": torch.zeros_like(off)})  # the same cells given as holes
    c = model(h, inv, {"cell_offset": torch.zeros_like(off)})
  assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1]) and not torch.equal(a[0], c[0])
  with pytest.raises(ValueError, match="takes the cell input 'cell_offset'"):
    model(h, inv)


def test_a_recorded_network_config_loads_with_the_keys_of_options_left_off_and_is_refused_with_them_on():
  from dataclasses import asdict

  cfg = egau_config(8, max_cell_offset=0.25, off_centre_input=True)
  recorded = {**asdict(cfg), "encoder_channels": [8, 16, 32, 64], "cell_inputs": [],
              "off_centre_beside_holes": True, "ceiling_margin": None}  # as egau.onnx records it
  assert NetConfig.from_dict(recorded) == cfg
  for key, on in (("cell_inputs", ["height_range"]), ("off_centre_beside_holes", False), ("ceiling_margin", 0.03)):
    with pytest.raises(UserError, match=f"sets '{key}', an option omnistair does not have"):
      NetConfig.from_dict({**recorded, key: on})
  with pytest.raises(UserError, match=r"unknown keys \['depth'\]"):
    NetConfig.from_dict({**recorded, "depth": 3})
