"""`omnistair bench decode --json`: one strict JSON document with the machine it ran on."""

import json

from omnistair.cli.main import main


def test_bench_decode_json_names_the_machine(capsys):
  assert main(["bench", "decode", "--points", "500", "--repeats", "3", "--generic-repeats", "1", "--json"]) == 0
  out, err = capsys.readouterr()
  doc = json.loads(out, parse_constant=lambda name: (_ for _ in ()).throw(ValueError(name)))
  # frame "livox_frame" + NUL: 12 bytes
  assert doc["points"] == 500 and doc["custom_msg_bytes"] == 4 + 12 + 12 + 20 + 20 * 500 - 1
  assert doc["custom_msg_numpy_ms_median"] > 0 and doc["custom_msg_generic_ms_median"] > 0
  assert doc["deskew_ms_median"] > 0
  assert {"cpu_model", "vector_isa", "logical_cores", "threads"} <= set(doc["machine"])
  assert doc["machine"]["threads"] == 1
  assert err.startswith("bench decode") and doc["machine"]["cpu_model"] in err


def test_bench_decode_flags_are_checked(capsys):
  assert main(["bench", "decode", "--points", "0"]) == 2
  err = capsys.readouterr().err
  assert err == "omnistair bench decode: error: --points must be >= 1, got 0\n"
