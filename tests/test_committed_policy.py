"""The committed policy's layout, record and not-worse rule (omnistair.committed_policy), on fake eval pairs."""

import copy
import json

import pytest

from omnistair import committed_policy as cp
from omnistair.errors import InputFileError


def _eval(steps=(40, 40), hazards=(4, 2), fell=(0, 1), vx=(0.0, 0.5, 0.6, 0.7, 0.8), heights=(0.05, 0.14)):
  """A loco_eval.json with one case per stair height pair and a tracking trace (dt 0.1 s, settle 0.2 s)."""
  rows = [{"height": h, "steps": s, "hazards": z, "riser_collisions": z, "edge_landings": 0,
           "safe_rate": 1 - z / s if s else None, "fell": f} for h, s, z, f in zip(heights, steps, hazards, fell)]
  return {"task": "Omnistair-Stairs-Unitree-G1", "policy": "model.pt", "device": "cuda:0", "tread": 0.3,
          "duration_s": 10.0, "settle_s": 0.2, "repeats": 1, "safe_stepping": {"forward_ascent": rows},
          "velocity_tracking": {"stair_height": 0.14, "command": 0.7, "dt": 0.1, "vx": list(vx)}}


def test_metrics_pool_footsteps_hazards_and_falls_and_track_after_settling():
  m = cp.eval_metrics(_eval())
  assert (m["footsteps"], m["hazards"], m["falls"], m["envs"]) == (80, 6, 1, 2)
  assert m["safe_rate"] == pytest.approx(1 - 6 / 80)
  # settle 0.2 s at dt 0.1: the first two samples are skipped; |0.6-0.7|, |0.7-0.7|, |0.8-0.7|
  assert m["tracking_error"] == pytest.approx(0.2 / 3)


def test_an_equal_or_better_eval_is_not_worse():
  old = _eval()
  assert cp.compare(old, copy.deepcopy(old))["not_worse"]
  better = _eval(hazards=(1, 0), fell=(0, 0), vx=(0, 0, 0.7, 0.7, 0.7))
  r = cp.compare(old, better)
  assert r["not_worse"] and r["reasons"] == []


@pytest.mark.parametrize("new, why", [
  (dict(fell=(1, 1)), "more falls: 2 > 1"),
  (dict(hazards=(6, 2)), "safe stepping rate"),  # 0.900 < 0.925 - 0.01
  (dict(vx=(0, 0, 0.5, 0.5, 0.5)), "tracking error"),  # 0.2 > 0.067 + 0.05
  (dict(steps=(0, 0), hazards=(0, 0)), "safe stepping rate None"),  # no footsteps at all
])
def test_a_regression_in_any_metric_is_worse(new, why):
  r = cp.compare(_eval(), _eval(**new))
  assert not r["not_worse"] and any(why in x for x in r["reasons"]), r["reasons"]


def test_within_the_tolerances_is_not_worse():
  # safe rate 0.925 -> 0.9167 (within 0.01), tracking 0.0667 -> 0.1 (within 0.05)
  r = cp.compare(_eval(), _eval(steps=(36, 36), hazards=(4, 2), vx=(0, 0, 0.6, 0.8, 0.6)))
  assert r["not_worse"], r["reasons"]


def test_evals_of_different_protocols_are_not_compared():
  r = cp.compare(_eval(), _eval(heights=(0.05, 0.23)))
  assert not r["not_worse"] and "different evaluation protocols (cases)" in r["reasons"][0]
  other = _eval()
  other["tread"] = 0.25
  assert "tread" in cp.compare(_eval(), other)["reasons"][0]


def _stage(first, last, env_steps, commit="abc"):
  return {"first_iteration": first, "last_iteration": last, "iterations": last - first + 1, "env_steps": env_steps,
          "num_envs": 4096, "gpu": "NVIDIA H100 80GB HBM3", "wall_s": 300.0, "commit": commit,
          "date": "2026-12-18T00:00:00Z"}


def test_records_add_up_over_stages_and_a_stage_must_continue_the_last():
  task = "Omnistair-Stairs-Unitree-G1"
  r1 = cp.next_record(None, _stage(0, 99, 9_830_400), task)
  assert (r1["iterations"], r1["env_steps"], r1["wall_s"], len(r1["stages"])) == (100, 9_830_400, 300.0, 1)
  r2 = cp.next_record(r1, _stage(100, 149, 4_915_200, "def"), task, {"bench": {"steps_per_s": 1.0}})
  assert (r2["iterations"], r2["env_steps"], r2["wall_s"], r2["commit"]) == (150, 14_745_600, 600.0, "def")
  assert r2["bench"] == {"steps_per_s": 1.0} and r2["stages"][0] == r1["stages"][0]
  with pytest.raises(InputFileError, match="did not resume from it"):
    cp.next_record(r1, _stage(0, 49, 100), task)
  with pytest.raises(InputFileError, match="task"):
    cp.next_record(r1, _stage(100, 149, 100), "Omnistair-Stairs-Naive-Unitree-G1")
  bad = dict(r2, env_steps=1)
  with pytest.raises(InputFileError, match="not the sum"):
    cp.check_record(bad)
  with pytest.raises(InputFileError, match="'gpu'"):
    cp.check_record({k: v for k, v in r2.items() if k != "gpu"})


def _stage_dir(path, rec, ev, big=False):
  path.mkdir(parents=True)
  for f in ("model.pt", "policy.onnx", "terrain_levels.csv"):
    (path / f).write_bytes(b"x" * ((16 << 20) + 1 if big and f == "model.pt" else 10))
  (path / "record.json").write_text(json.dumps(rec))
  (path / "loco_eval.json").write_text(json.dumps(ev))
  return path


def test_promote_commits_the_first_stage_then_only_a_not_worse_one(tmp_path):
  task = "Omnistair-Stairs-Unitree-G1"
  policy = tmp_path / "policy"
  r1 = cp.next_record(None, _stage(0, 99, 100), task)
  v = cp.promote(_stage_dir(tmp_path / "s1", r1, _eval()), policy)
  assert v["promoted"] and v["old"] is None and cp.present(policy)
  assert json.loads((policy / "record.json").read_text()) == r1
  r2 = cp.next_record(r1, _stage(100, 149, 50), task)
  worse = _stage_dir(tmp_path / "s2", r2, _eval(fell=(2, 2)))
  v = cp.promote(worse, policy)
  assert not v["promoted"] and not v["not_worse"]
  assert json.loads((policy / "record.json").read_text()) == r1  # untouched
  good = _stage_dir(tmp_path / "s3", r2, _eval(hazards=(0, 0)))
  assert not cp.promote(good, policy, dry_run=True)["promoted"]
  assert json.loads((policy / "record.json").read_text()) == r1
  assert cp.promote(good, policy)["promoted"]
  assert json.loads((policy / "record.json").read_text()) == r2


def test_promote_refuses_an_unrelated_incomplete_or_oversized_stage(tmp_path):
  task = "Omnistair-Stairs-Unitree-G1"
  policy = tmp_path / "policy"
  r1 = cp.next_record(None, _stage(0, 99, 100), task)
  cp.promote(_stage_dir(tmp_path / "s1", r1, _eval()), policy)
  fresh = cp.next_record(None, _stage(0, 199, 300), task)
  with pytest.raises(InputFileError, match="did not resume from it"):
    cp.promote(_stage_dir(tmp_path / "s2", fresh, _eval()), policy)
  incomplete = _stage_dir(tmp_path / "s3", r1, _eval())
  (incomplete / "policy.onnx").unlink()
  with pytest.raises(InputFileError, match="no policy.onnx"):
    cp.promote(incomplete, policy)
  with pytest.raises(InputFileError, match="over 16777216 bytes: model.pt"):
    cp.promote(_stage_dir(tmp_path / "s4", r1, _eval(), big=True), policy)


def test_the_cli_prints_json_and_exits_1_when_worse_2_on_a_bad_file(tmp_path, capsys):
  (tmp_path / "old.json").write_text(json.dumps(_eval()))
  (tmp_path / "new.json").write_text(json.dumps(_eval(fell=(3, 3))))
  assert cp.main(["compare", str(tmp_path / "old.json"), str(tmp_path / "old.json")]) == 0
  assert json.loads(capsys.readouterr().out)["not_worse"] is True
  assert cp.main(["compare", str(tmp_path / "old.json"), str(tmp_path / "new.json")]) == 1
  assert json.loads(capsys.readouterr().out)["not_worse"] is False
  (tmp_path / "bad.json").write_text("{")
  assert cp.main(["compare", str(tmp_path / "old.json"), str(tmp_path / "bad.json")]) == 2
  err = capsys.readouterr().err.strip()
  assert err.startswith("committed_policy compare: error: ") and "bad.json" in err and "\n" not in err


def test_the_committed_layout_documents_every_file():
  """omnistair/assets/policy/ holds its README (no policy is committed yet); the README names every file."""
  readme = (cp.POLICY_DIR / "README.md").read_text()
  for f in cp.FILES:
    assert f"`{f}`" in readme, f
  for k in list(cp.RECORD_KEYS) + list(cp.STAGE_KEYS):
    assert f"`{k}`" in readme, k
