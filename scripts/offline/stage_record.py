"""record.json of a training stage (train_stage.sh's last step): the committed policy's record continued.

  python scripts/offline/stage_record.py WORK OUT --gpu NAME --commit SHA [--previous POLICY/record.json]

Reads WORK/summary.json (``loco train --json``), WORK/timings.tsv (stage, seconds, exit code),
WORK/compact.json (compact_checkpoint.py), WORK/bench.json (``bench loco --json``) and OUT/loco_eval.json
where they exist, and writes OUT/record.json (omnistair.committed_policy: RECORD_KEYS, one more stage).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from omnistair import strict_json
from omnistair.committed_policy import eval_metrics, next_record, read_record
from omnistair.errors import InputFileError


def _json(path: Path) -> dict | None:
  try:
    return json.loads(path.read_text())
  except (OSError, ValueError):
    return None


def stage_entry(summary: dict, gpu: str, commit: str, timings: dict) -> dict:
  """The stage's entry in record.json from ``loco train``'s summary."""
  n = int(summary["iterations"])
  # env_steps_per_s is iterations x envs x steps-per-env / wall: times wall, an integer up to rounding
  env_steps = int(round(summary["env_steps_per_s"] * summary["wall_s"]))
  return {"first_iteration": int(summary["last_iteration"]) - n + 1, "last_iteration": int(summary["last_iteration"]),
          "iterations": n, "env_steps": env_steps, "num_envs": int(summary["num_envs"]), "gpu": gpu,
          "wall_s": round(float(summary["wall_s"]), 1), "commit": commit,
          "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
          "env_steps_per_s": summary["env_steps_per_s"], "device": summary["device"],
          "final_terrain_level": summary.get("final_terrain_level"),
          "final_mean_episode_length": summary.get("final_mean_episode_length"),
          "reward_weight_overrides": summary.get("reward_weight_overrides", {}), "timings_s": timings}


def main() -> int:
  ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  ap.add_argument("work", type=Path)
  ap.add_argument("out", type=Path)
  ap.add_argument("--gpu", required=True)
  ap.add_argument("--commit", required=True)
  ap.add_argument("--previous", type=Path)
  a = ap.parse_args()
  timings = {}
  tsv = a.work / "timings.tsv"
  for ln in tsv.read_text().splitlines() if tsv.is_file() else ():
    name, seconds, rc = ln.split("\t")
    timings[name] = {"s": float(seconds), "rc": int(rc)}
  summary = _json(a.work / "summary.json")
  try:
    if summary is None:
      raise InputFileError(f"{a.work / 'summary.json'}: no training summary (the training failed)")
    previous = read_record(a.previous) if a.previous and a.previous.is_file() else None
    extra = {"checkpoint": _json(a.work / "compact.json"), "bench": _json(a.work / "bench.json")}
    ev = _json(a.out / "loco_eval.json")
    extra["eval"] = eval_metrics(ev) if ev else None
    rec = next_record(previous, stage_entry(summary, a.gpu, a.commit, timings), summary["task"], extra)
  except InputFileError as e:
    print(f"stage_record.py: error: {e}", file=sys.stderr)
    return 2
  (a.out / "record.json").write_text(strict_json.dumps(rec, indent=1) + "\n")
  s = rec["stages"][-1]
  print(f"stage_record.py: stage {len(rec['stages'])}: iterations {s['first_iteration']}-{s['last_iteration']}, "
        f"{s['env_steps']} env-steps at {s['env_steps_per_s']:.0f}/s on {s['gpu']}; total {rec['iterations']} "
        f"iterations, {rec['env_steps']} env-steps", file=sys.stderr)
  return 0


if __name__ == "__main__":
  sys.exit(main())
