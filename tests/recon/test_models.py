import pytest
import torch

from omnistair.grid import NX, NY
from omnistair.recon.models import (EGAU, LateBranchUNet, NetConfig, baseline_config, build_model, count_parameters,
                                    egau_config, light_egau_config)

PAPER_PARAMS = 2.76e6


def test_egau_has_the_papers_size_and_baseline_matches_within_10_percent():
  n_egau = count_parameters(EGAU(egau_config()))
  n_base = count_parameters(LateBranchUNet(baseline_config()))
  print(f"EGAU params {n_egau}, baseline params {n_base}, light EGAU {count_parameters(EGAU(light_egau_config()))}")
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


def test_unknown_model_is_rejected():
  with pytest.raises(ValueError, match="must be one of"):
    build_model(NetConfig(model="unet3d"))


ALL_CELL_INPUTS = ("height_range", "cell_offset", "sub_cells")


@pytest.mark.parametrize("cfg", [egau_config(8, cell_inputs=ALL_CELL_INPUTS),
                                 baseline_config(8, cell_inputs=ALL_CELL_INPUTS)])
def test_a_network_with_cell_inputs_uses_them_and_requires_them(cfg):
  model = build_model(cfg).eval()
  assert model.encoder.blocks[0][0].in_channels == 13  # height, invalid, range, offset x, y, 4 x (quadrant dh, seen)
  h = torch.randn(2, NX, NY) * 0.1
  inv = torch.rand(2, NX, NY) < 0.3
  flat, riser = torch.zeros(2, NX, NY), torch.zeros(2, NX, NY)
  riser[:, 14] = 0.15  # one row of cells crossed by a riser
  centred, aside = torch.zeros(2, NX, NY, 2), torch.zeros(2, NX, NY, 2)
  aside[:, 14, :, 0] = 0.4  # that row's returns lie at the cells' forward sides
  seen, stepped = torch.zeros(2, NX, NY, 2, 2, 2), torch.zeros(2, NX, NY, 2, 2, 2)
  seen[..., 1] = 1.0
  stepped[..., 1] = 1.0
  stepped[:, 14, :, 1, :, 0] = 0.15  # that row's front quadrants a riser above the rear ones
  with torch.no_grad():
    a = model(h, inv, {"height_range": flat, "cell_offset": centred, "sub_cells": seen})[0]
    b = model(h, inv, {"height_range": riser, "cell_offset": centred, "sub_cells": seen})[0]
    c = model(h, inv, {"height_range": flat, "cell_offset": aside, "sub_cells": seen})[0]
    e = model(h, inv, {"height_range": flat, "cell_offset": centred, "sub_cells": stepped})[0]
    garbage = {"height_range": torch.where(inv, torch.full_like(riser, 9.0), flat),
               "cell_offset": torch.where(inv[..., None], torch.full_like(aside, 9.0), centred),
               "sub_cells": torch.where(inv[..., None, None, None], torch.full_like(seen, 9.0), seen)}
    d = model(h, inv, garbage)[0]  # garbage in invalid cells
  assert not torch.allclose(a, b) and not torch.allclose(a, c) and not torch.allclose(a, e) and torch.equal(a, d)
  with pytest.raises(ValueError, match="takes the cell input 'height_range'"):
    model(h, inv)
  with pytest.raises(ValueError, match="takes the cell input 'cell_offset'"):
    model(h, inv, {"height_range": flat})
  with pytest.raises(ValueError, match="takes the cell input 'sub_cells'"):
    model(h, inv, {"height_range": flat, "cell_offset": centred})
  plain = build_model(egau_config(8) if cfg.model == "egau" else baseline_config(8))
  assert plain.encoder.blocks[0][0].in_channels == 2
  from omnistair.recon.models import count_macs
  # the first conv sees 11 more input channels: 28 * 20 cells * 8 filters * 11 channels * 9 taps more
  assert count_macs(model) - count_macs(plain) == NX * NY * 8 * 11 * 9
  with pytest.raises(ValueError, match="cell_inputs must be distinct names"):
    build_model(egau_config(8, cell_inputs=("height_range", "normals")))
  with pytest.raises(ValueError, match="cell_inputs must be distinct names"):
    build_model(egau_config(8, cell_inputs=("cell_offset", "cell_offset")))


def test_mirroring_a_cell_input_flips_y_the_offsets_y_sign_and_the_quadrants_sides():
  from omnistair.recon.models import mirror_cell_input

  off = torch.zeros(1, NX, NY, 2)
  off[0, 3, 0] = torch.tensor([0.1, 0.2])  # the rightmost cell of row 3, returns forward and left
  m = mirror_cell_input("cell_offset", off)
  assert torch.equal(m[0, 3, NY - 1], torch.tensor([0.1, -0.2])) and float(m.abs().sum()) == pytest.approx(0.3)
  r = torch.zeros(1, NX, NY)
  r[0, 3, 0] = 0.15
  assert mirror_cell_input("height_range", r)[0, 3, NY - 1] == pytest.approx(0.15)
  sub = torch.zeros(1, NX, NY, 2, 2, 2)
  sub[0, 3, 0, 1, 0] = torch.tensor([0.15, 1.0])  # the rightmost cell of row 3: its front-right quadrant
  ms = mirror_cell_input("sub_cells", sub)
  assert torch.equal(ms[0, 3, NY - 1, 1, 1], torch.tensor([0.15, 1.0])) and float(ms.sum()) == pytest.approx(1.15)
  ceiling = torch.full((1, NX, NY, 2, 2), 100.0)
  ceiling[0, 3, 0, 1, 0] = 0.3  # the rightmost cell of row 3: its front-right quadrant
  mc = mirror_cell_input("ray_ceiling", ceiling)
  assert mc[0, 3, NY - 1, 1, 1] == pytest.approx(0.3) and int((mc < 100).sum()) == 1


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
  steps_only = off_centre_cells(h, inv, off, 0.25, beside_holes=False)
  assert steps_only.sum() == 2 and steps_only[:, 5, 5].all()  # the cell beside the step, not the one beside the hole


@pytest.mark.parametrize("make", [egau_config, baseline_config])
def test_with_off_centre_input_the_rule_marks_cells_in_a_third_channel_and_keeps_their_heights(make):
  model = build_model(make(8, max_cell_offset=0.25, off_centre_input=True)).eval()
  assert model.cfg.runtime_inputs == ("cell_offset",) and model.encoder.blocks[0][0].in_channels == 3
  h, inv, off, want = _off_centre_case()
  x, measured = model._inputs(h, inv, {"cell_offset": off})  # [B, 3, NX, NY]
  assert torch.equal(x[:, 2], want.float()) and torch.equal(x[:, 1], inv.float())
  assert torch.equal(measured, h * ~inv) and x[0, 0, 5, 5] == 0.0 and x[0, 0, 14, 3] == 0.15 / model.cfg.height_scale
  with pytest.raises(ValueError, match="off_centre_input needs max_cell_offset"):
    build_model(make(8, off_centre_input=True))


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
  both = build_model(make(8, cell_inputs=("cell_offset",), max_cell_offset=0.25))
  assert both.cfg.runtime_inputs == ("cell_offset",) and both.encoder.blocks[0][0].in_channels == 4
  with pytest.raises(ValueError, match="max_cell_offset must be a positive number"):
    build_model(make(8, max_cell_offset=0.0))
  steps_only = build_model(make(8, max_cell_offset=0.25, off_centre_beside_holes=False)).eval()
  steps_only.load_state_dict(model.state_dict())
  beside_step = far.clone()
  beside_step[:, 14, 3] = False  # the cell beside the hole stays measured
  with torch.no_grad():
    d = steps_only(h, inv, {"cell_offset": off})
    e = model(h, inv | beside_step, {"cell_offset": torch.zeros_like(off)})
  assert torch.equal(d[0], e[0]) and not torch.equal(d[0], a[0])


@pytest.mark.parametrize("make", [egau_config, baseline_config])
def test_with_ceiling_margin_the_cells_above_the_lowest_ray_are_marked_in_one_more_channel(make):
  from omnistair.recon.models import above_lowest_ray

  model = build_model(make(8, ceiling_margin=0.03)).eval()
  assert model.cfg.runtime_inputs == ("ray_ceiling",) and model.encoder.blocks[0][0].in_channels == 3
  # flat ground at 0.1 m, rays 0.2 m above it; over one quadrant of cell (5, 5) a ray passed at 0.05 m
  # (5 cm under its reading: marked), over one of (6, 6) at 0.08 m (2 cm: within the margin), and over
  # the unmeasured cell (7, 7) at 0 m (not a measured cell: not marked)
  h = torch.full((1, NX, NY), 0.1)
  inv = torch.zeros(1, NX, NY, dtype=torch.bool)
  inv[0, 7, 7] = True
  ceil = torch.full((1, NX, NY, 2, 2), 0.3)
  ceil[0, 5, 5, 1, 0], ceil[0, 6, 6, 0, 1], ceil[0, 7, 7, 0, 0] = 0.05, 0.08, 0.0
  want = torch.zeros(1, NX, NY, dtype=torch.bool)
  want[0, 5, 5] = True
  assert torch.equal(above_lowest_ray(h, inv, ceil, 0.03), want)
  x, measured = model._inputs(h, inv, {"ray_ceiling": ceil})
  assert torch.equal(x[:, 2], want.float()) and torch.equal(measured, h * ~inv)  # heights kept
  with pytest.raises(ValueError, match="takes the cell input 'ray_ceiling'"):
    model(h, inv)
  with pytest.raises(ValueError, match="ceiling_margin must be a height"):
    build_model(make(8, ceiling_margin=-0.01))
  both = build_model(make(8, max_cell_offset=0.25, off_centre_input=True, ceiling_margin=0.03))
  assert both.cfg.runtime_inputs == ("cell_offset", "ray_ceiling") and both.encoder.blocks[0][0].in_channels == 4


def test_mirroring_ray_ceilings_flips_y_and_the_quadrants_sides():
  from omnistair.recon.models import mirror_cell_input

  c = torch.zeros(1, NX, NY, 2, 2)
  c[0, 3, 0, 1, 0] = 0.15  # the rightmost cell of row 3: its front-right quadrant
  m = mirror_cell_input("ray_ceiling", c)
  assert m[0, 3, NY - 1, 1, 1] == pytest.approx(0.15) and float(m.sum()) == pytest.approx(0.15)

