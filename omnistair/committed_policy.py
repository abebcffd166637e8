"""The committed stair policy (omnistair/assets/policy/): its files, its record, and the rule that a
training stage replaces it only when `loco eval` is not worse (no dependencies).

A policy folder holds

* ``model.pt``: the checkpoint the next stage resumes from (at most 16 MiB: parameters in float32,
  Adam's moments in bfloat16; scripts/offline/compact_checkpoint.py);
* ``policy.onnx``: ``loco export`` of it;
* ``terrain_levels.csv``: the curriculum curve of all stages so far (Fig. 5 (b));
* ``loco_eval.json``: ``loco eval`` of it;
* ``record.json``: what made it (:data:`RECORD_KEYS`): iterations, env-steps, GPU, training wall time
  and commit, in total and per stage.

The rule (:func:`compare`): on the same evaluation protocol (task, stair heights per case, tread,
durations, repeats), the new policy is not worse when it has no more falls, a pooled safe stepping
rate no lower than the old one's less :data:`SAFE_RATE_TOL`, and a velocity tracking error no larger
than the old one's plus :data:`TRACKING_TOL`. Different protocols are not compared (re-run
``loco eval`` of the committed checkpoint with the new protocol first).

``python -m omnistair.committed_policy compare OLD_EVAL NEW_EVAL`` and ``... promote STAGE_DIR
[--policy-dir DIR] [--dry-run]`` print one JSON document; exit code 0 when not worse (promoted), 1
when worse (nothing replaced), 2 on an unusable file (one line on stderr).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from omnistair import strict_json
from omnistair.errors import InputFileError

POLICY_DIR = Path(__file__).resolve().parent / "assets" / "policy"
FILES = ("model.pt", "policy.onnx", "terrain_levels.csv", "loco_eval.json", "record.json")
MAX_FILE_BYTES = 16 << 20
"""Each file at most 16 MiB: what one result file of a GPU run may be, and small enough to commit."""
SCHEMA = 1
RECORD_KEYS = {"schema": int, "task": str, "iterations": int, "env_steps": int, "num_envs": int, "gpu": str,
               "wall_s": (int, float), "commit": str, "stages": list}
"""record.json: totals over all stages (iterations = the next iteration to run), the last stage's GPU,
env count and commit, and ``stages``, one entry per stage with :data:`STAGE_KEYS`."""
STAGE_KEYS = {"first_iteration": int, "last_iteration": int, "iterations": int, "env_steps": int, "num_envs": int,
              "gpu": str, "wall_s": (int, float), "commit": str, "date": str}
SAFE_RATE_TOL = 0.01
TRACKING_TOL = 0.05
"""m/s of mean |vx - command| on the tracking stair."""


def _load_json(path: Path, what: str) -> dict:
  try:
    data = json.loads(Path(path).read_text())
  except FileNotFoundError:
    raise InputFileError(f"{path}: no such {what}") from None
  except (ValueError, UnicodeDecodeError) as e:
    raise InputFileError(f"{path}: not a JSON {what} ({e})") from e
  if not isinstance(data, dict):
    raise InputFileError(f"{path}: not a {what} (a JSON object)")
  return data


def _check_keys(data: dict, keys: dict, where: str) -> None:
  for k, t in keys.items():
    if k not in data:
      raise InputFileError(f"{where}: no {k!r}")
    if not isinstance(data[k], t) or isinstance(data[k], bool):
      raise InputFileError(f"{where}: {k!r} is {data[k]!r}, not {getattr(t, '__name__', 'a number')}")


def check_record(rec: dict, where: str = "record.json") -> dict:
  """``rec`` if it follows :data:`RECORD_KEYS` and :data:`STAGE_KEYS` and its totals add up; else InputFileError."""
  _check_keys(rec, RECORD_KEYS, where)
  if rec["schema"] != SCHEMA:
    raise InputFileError(f"{where}: schema {rec['schema']}, this code reads {SCHEMA}")
  if not rec["stages"]:
    raise InputFileError(f"{where}: no stages")
  for i, s in enumerate(rec["stages"]):
    if not isinstance(s, dict):
      raise InputFileError(f"{where}: stage {i + 1} is no object")
    _check_keys(s, STAGE_KEYS, f"{where}: stage {i + 1}")
  if rec["env_steps"] != sum(s["env_steps"] for s in rec["stages"]):
    raise InputFileError(f"{where}: env_steps {rec['env_steps']} is not the sum over its stages")
  if rec["iterations"] != rec["stages"][-1]["last_iteration"] + 1:
    raise InputFileError(f"{where}: iterations {rec['iterations']} is not the last stage's last iteration + 1")
  return rec


def read_record(path: Path) -> dict:
  return check_record(_load_json(path, "policy record"), str(path))


def present(policy_dir: Path = POLICY_DIR) -> bool:
  """Whether ``policy_dir`` holds a policy (all of :data:`FILES`)."""
  return all((Path(policy_dir) / f).is_file() for f in FILES)


def next_record(previous: dict | None, stage: dict, task: str, extra: dict | None = None) -> dict:
  """The record after ``stage`` (:data:`STAGE_KEYS`) continued ``previous`` (None: the first stage)."""
  _check_keys(stage, STAGE_KEYS, "stage")
  stages = (list(previous["stages"]) if previous else []) + [stage]
  if previous is not None:
    if previous["task"] != task:
      raise InputFileError(f"the committed policy is of task {previous['task']}, the stage trained {task}")
    if stage["first_iteration"] != previous["iterations"]:
      raise InputFileError(f"the stage started at iteration {stage['first_iteration']}, the committed policy "
                           f"ends before {previous['iterations']}: it did not resume from it")
  rec = {"schema": SCHEMA, "task": task, "iterations": stage["last_iteration"] + 1,
         "env_steps": sum(s["env_steps"] for s in stages), "num_envs": stage["num_envs"], "gpu": stage["gpu"],
         "wall_s": sum(s["wall_s"] for s in stages), "commit": stage["commit"], "stages": stages, **(extra or {})}
  return check_record(rec, "new record")


# ------------------------------------------------------------------------------------------- the rule


def _protocol(ev: dict) -> dict:
  return {"task": ev.get("task"), "tread": ev.get("tread"), "duration_s": ev.get("duration_s"),
          "settle_s": ev.get("settle_s"), "repeats": ev.get("repeats"),
          "cases": {c: [r.get("height") for r in rows] for c, rows in sorted(ev["safe_stepping"].items())},
          "tracking": {k: ev["velocity_tracking"].get(k) for k in ("stair_height", "command")}}


def eval_metrics(ev: dict, where: str = "loco_eval.json") -> dict:
  """Pooled numbers of a ``loco eval`` result: footsteps, hazards, safe rate, falls, tracking error."""
  if not isinstance(ev.get("safe_stepping"), dict) or not isinstance(ev.get("velocity_tracking"), dict):
    raise InputFileError(f"{where}: not a `loco eval` result (no safe_stepping / velocity_tracking)")
  rows = [r for rs in ev["safe_stepping"].values() for r in rs]
  try:
    steps, hazards, falls = (sum(int(r[k]) for r in rows) for k in ("steps", "hazards", "fell"))
  except (KeyError, TypeError, ValueError) as e:
    raise InputFileError(f"{where}: a safe_stepping row lacks steps/hazards/fell ({e})") from e
  vt = ev["velocity_tracking"]
  vx, dt, cmd = vt.get("vx") or [], vt.get("dt"), vt.get("command")
  skip = int(round(float(ev.get("settle_s") or 0.0) / dt)) if dt else 0
  tail = [v for v in vx[skip:] if v is not None]
  return {"footsteps": steps, "hazards": hazards, "safe_rate": (1.0 - hazards / steps) if steps else None,
          "falls": falls, "envs": len(rows),
          "tracking_error": (sum(abs(v - cmd) for v in tail) / len(tail)) if tail and cmd is not None else None}


def compare(old: dict, new: dict) -> dict:
  """Whether the ``new`` eval result is not worse than ``old`` (module docstring); reasons when it is."""
  m_old, m_new = eval_metrics(old, "old loco_eval.json"), eval_metrics(new, "new loco_eval.json")
  reasons = []
  p_old, p_new = _protocol(old), _protocol(new)
  if p_old != p_new:
    diff = sorted(k for k in p_old if p_old[k] != p_new[k])
    reasons.append(f"different evaluation protocols ({', '.join(diff)}): re-run loco eval of the committed "
                   f"checkpoint with the new one")
  else:
    if m_new["falls"] > m_old["falls"]:
      reasons.append(f"more falls: {m_new['falls']} > {m_old['falls']}")
    if m_old["safe_rate"] is not None and (m_new["safe_rate"] is None
                                           or m_new["safe_rate"] < m_old["safe_rate"] - SAFE_RATE_TOL):
      reasons.append(f"safe stepping rate {m_new['safe_rate']} < {m_old['safe_rate']:.4f} - {SAFE_RATE_TOL}")
    if m_old["tracking_error"] is not None and (m_new["tracking_error"] is None
                                                or m_new["tracking_error"] > m_old["tracking_error"] + TRACKING_TOL):
      reasons.append(f"tracking error {m_new['tracking_error']} > {m_old['tracking_error']:.4f} + {TRACKING_TOL}")
  return {"not_worse": not reasons, "reasons": reasons, "old": m_old, "new": m_new}


def promote(stage_dir: Path, policy_dir: Path = POLICY_DIR, dry_run: bool = False) -> dict:
  """Replace the policy in ``policy_dir`` by the stage's when its eval is not worse (or none is committed).

  The stage folder (train_stage.sh's OUT) must hold all of :data:`FILES`, each at most 16 MiB, with a
  record that continues the committed one.
  """
  stage_dir, policy_dir = Path(stage_dir), Path(policy_dir)
  missing = [f for f in FILES if not (stage_dir / f).is_file()]
  if missing:
    raise InputFileError(f"{stage_dir}: no {', '.join(missing)} "
                         f"(a stage folder of train_stage.sh holds {', '.join(FILES)})")
  sizes = {f: (stage_dir / f).stat().st_size for f in FILES}
  big = [f"{f} ({n} bytes)" for f, n in sizes.items() if n > MAX_FILE_BYTES]
  if big:
    raise InputFileError(f"{stage_dir}: over {MAX_FILE_BYTES} bytes: {', '.join(big)}")
  new_rec = read_record(stage_dir / "record.json")
  new_ev = _load_json(stage_dir / "loco_eval.json", "loco eval result")
  if present(policy_dir):
    old_rec = read_record(policy_dir / "record.json")
    if new_rec["stages"][:-1] != old_rec["stages"]:
      raise InputFileError(f"{stage_dir / 'record.json'}: its earlier stages are not those of the committed "
                           f"policy ({policy_dir / 'record.json'}): the stage did not resume from it")
    verdict = compare(_load_json(policy_dir / "loco_eval.json", "loco eval result"), new_ev)
  else:
    verdict = {"not_worse": True, "reasons": [], "old": None, "new": eval_metrics(new_ev)}
    verdict["note"] = "no committed policy: the first stage is committed"
  verdict.update(stage=str(stage_dir), policy_dir=str(policy_dir), iterations=new_rec["iterations"],
                 promoted=bool(verdict["not_worse"] and not dry_run))
  if verdict["promoted"]:
    policy_dir.mkdir(parents=True, exist_ok=True)
    for f in FILES:
      shutil.copyfile(stage_dir / f, policy_dir / f)
  return verdict


def main(argv: list[str] | None = None) -> int:
  import argparse
  import sys

  ap = argparse.ArgumentParser(prog="python -m omnistair.committed_policy", description=__doc__.split("\n\n")[0])
  sub = ap.add_subparsers(dest="command", required=True)
  p = sub.add_parser("compare", help="is NEW_EVAL not worse than OLD_EVAL (loco_eval.json files)")
  p.add_argument("old_eval", type=Path)
  p.add_argument("new_eval", type=Path)
  p = sub.add_parser("promote", help="replace the committed policy by a stage's when not worse")
  p.add_argument("stage_dir", type=Path)
  p.add_argument("--policy-dir", type=Path, default=POLICY_DIR)
  p.add_argument("--dry-run", action="store_true", help="compare only; copy nothing")
  a = ap.parse_args(argv)
  try:
    if a.command == "compare":
      res = compare(_load_json(a.old_eval, "loco eval result"), _load_json(a.new_eval, "loco eval result"))
    else:
      res = promote(a.stage_dir, a.policy_dir, a.dry_run)
  except InputFileError as e:
    print(f"committed_policy {a.command}: error: {e}", file=sys.stderr)
    return 2
  print(strict_json.dumps(res, indent=2))
  return 0 if res["not_worse"] else 1


if __name__ == "__main__":
  raise SystemExit(main())
