"""Every `bench` command's JSON records the machine it ran on (CPU model, vector ISA, threads,
library versions) under "machine", and names it on stderr; the table names it too."""

import json

import pytest

from omnistair.cli.main import main
from omnistair.machine import machine_label


def check_machine(doc: dict, threads: int) -> None:
  m = doc["machine"]
  assert m["cpu_model"] and m["vector_isa"] in ("avx512", "avx2", "avx", "sse", "none")
  assert m["avx512"] is (m["vector_isa"] == "avx512")
  assert m["threads"] == threads and m["logical_cores"] >= 1
  assert {"numpy", "onnxruntime", "torch", "mujoco"} <= set(m["libraries"])


@pytest.mark.parametrize("args,threads", [
  (["bench", "lidar", "--frames", "2"], 1),
  (["bench", "mapping", "--frames", "4"], 1),  # 4 real frames make the one 24,000-point frame it times
  (["bench", "soak", "--minutes", "0.11"], 1),
  (["bench", "recon", "--iters", "2", "--warmup", "1", "--no-light"], 1),
])
def test_bench_json_records_the_machine(args, threads, capsys):
  assert main([*args, "--json"]) == 0
  out, err = capsys.readouterr()
  doc = json.loads(out)
  check_machine(doc, threads)
  assert machine_label(doc["machine"]) in err


def test_bench_table_names_the_machine(capsys, monkeypatch):
  monkeypatch.setenv("COLUMNS", "100")
  assert main(["bench", "lidar", "--frames", "2"]) == 0
  from omnistair.machine import machine_info

  assert machine_label(machine_info(1)) in capsys.readouterr().out
