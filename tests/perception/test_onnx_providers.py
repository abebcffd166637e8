"""`--providers` of the onboard commands (omnistair.perception.onnx_session): the first provider this onnxruntime
build offers runs, one stderr line says when a requested one is skipped, none available is a one-line error,
an unknown name a usage error (exit 2). Run on this machine's CPU build of onnxruntime."""

from pathlib import Path

import onnxruntime as ort
import pytest

from omnistair.cli.main import main
from omnistair.errors import UsageError
from omnistair.perception import onnx_session
from omnistair.perception.onnx_session import ProviderError, parse_providers, select_providers
from omnistair.perception.recon_onnx import SHIPPED_MODEL, ReconRunner

POLICY = Path(__file__).resolve().parents[2] / "omnistair/assets/policies/unitree_rl_lab_g1_velocity"
CPU = "CPUExecutionProvider"
pytestmark = pytest.mark.skipif("CUDAExecutionProvider" in ort.get_available_providers()
                                or "TensorrtExecutionProvider" in ort.get_available_providers(),
                                reason="these tests assume a CPU-only onnxruntime build")


@pytest.fixture(autouse=True)
def fresh_reports(monkeypatch):
  monkeypatch.setattr(onnx_session, "_reported", set())


def test_parse_providers_names_and_rejects_unknown_ones():
  assert parse_providers("tensorrt, cuda,cpu") == ("TensorrtExecutionProvider", "CUDAExecutionProvider", CPU)
  assert parse_providers("CPU") == (CPU,)
  for bad in ("gpu", "cuda,npu", " , "):
    with pytest.raises(UsageError) as e:
      parse_providers(bad)
    assert "\n" not in str(e.value) and "--providers" in str(e.value)


def test_select_providers_takes_the_first_offered_and_says_why_in_one_line():
  assert select_providers(["CUDAExecutionProvider", CPU], [CPU]) == \
    ([CPU], "onnxruntime: CUDAExecutionProvider not available in this build (available: CPU); "
     "running CPUExecutionProvider")
  assert select_providers([CPU], [CPU]) == ([CPU], None)
  trt = ["TensorrtExecutionProvider", "CUDAExecutionProvider", CPU]
  assert select_providers(trt, trt) == (trt, None)
  with pytest.raises(ProviderError):
    select_providers(["TensorrtExecutionProvider"], [CPU])


def test_cpu_runs_silently(capsys):
  r = ReconRunner(SHIPPED_MODEL, num_threads=1, providers=parse_providers("cpu"))
  assert r.session.get_providers() == [CPU]
  assert capsys.readouterr().err == ""


def test_cuda_then_cpu_falls_back_to_the_cpu_with_one_line(capsys):
  wanted = parse_providers("cuda,cpu")
  r = ReconRunner(SHIPPED_MODEL, num_threads=1, providers=wanted)
  from omnistair.deploy.policy import PolicyModel

  p = PolicyModel(POLICY, providers=wanted)
  assert r.session.get_providers() == [CPU] and p.session.get_providers() == [CPU]
  err = capsys.readouterr().err.splitlines()
  assert len(err) == 1, err  # both sessions, one line
  assert "CUDAExecutionProvider not available in this build" in err[0]
  assert err[0].endswith("running CPUExecutionProvider")


def test_tensorrt_alone_is_a_one_line_error():
  with pytest.raises(ProviderError) as e:
    ReconRunner(SHIPPED_MODEL, num_threads=1, providers=parse_providers("tensorrt"))
  assert "\n" not in str(e.value) and "TensorrtExecutionProvider not available" in str(e.value)


@pytest.mark.parametrize("argv", [["map", "serve"], ["deploy", "run", "--policy", str(POLICY)],
                                  ["deploy", "sim", "--policy", str(POLICY)],
                                  ["replay", "--bag", "no_such.bag"]])
def test_an_unknown_provider_is_a_usage_error_of_each_command(argv, capsys):
  assert main([*argv, "--providers", "gpu"]) == 2
  err = capsys.readouterr().err.strip().splitlines()
  assert len(err) == 1 and "unknown provider 'gpu'" in err[0], err


def test_deploy_run_with_tensorrt_alone_fails_in_one_line_before_any_dds(capsys, monkeypatch):
  import omnistair.cli.deploy_dds as deploy_dds

  monkeypatch.setattr(deploy_dds, "open_node", lambda dds: pytest.fail("DDS opened before the policy"))
  assert main(["deploy", "run", "--policy", str(POLICY), "--providers", "tensorrt"]) == 2
  err = capsys.readouterr().err.strip().splitlines()
  assert len(err) == 1 and "TensorrtExecutionProvider not available" in err[0], err


def test_map_serve_passes_the_parsed_providers_to_the_egau_session(capsys, monkeypatch):
  import omnistair.cli.map_serve as map_serve
  import omnistair.dds.map_server as map_server

  seen = {}

  class Stop(Exception):
    pass

  def fake_server(dds, topics, out, cfg, maps="egau", recon_model=None, providers=None, **kw):
    seen["session"] = ReconRunner(SHIPPED_MODEL, num_threads=1, providers=providers).session
    seen["providers"] = providers
    raise Stop

  monkeypatch.setattr(map_serve, "open_node", lambda dds: None)
  monkeypatch.setattr(map_server, "MapServer", fake_server)
  with pytest.raises(Stop):
    map_serve.serve(providers="cuda,cpu")
  assert seen["providers"] == ("CUDAExecutionProvider", CPU)
  assert seen["session"].get_providers() == [CPU]
  assert len(capsys.readouterr().err.strip().splitlines()) == 1
