#!/usr/bin/env bash
# Rehearse the offline GPU run on this CPU machine, end to end:
#   1. resolve the closure for this machine's Python (resolve.py --out DIR/resolved: it differs from the
#      host's 3.12 one in a few versions, printed), build the kit from it (build_kit.sh), then delete
#      the downloaded wheels: only the parts and the manifest remain;
#   2. a fresh virtualenv stands in for the host: the CPU torch (torch==2.13.0) and the packages
#      DIR/resolved/kit_host_side.txt says the host provides (none of the kit's);
#   3. install.sh from the parts alone (pip --no-index --no-deps --target), one-iteration CPU smoke;
#   4. train_stage.sh: two PPO iterations of the stair task from scratch, compact checkpoint, export,
#      loco eval, bench loco; the result is promoted as the first stage of a scratch policy folder;
#   5. train_stage.sh again, resuming from that policy for one iteration, and the not-worse rule.
# Warp compiles into a fresh kernel cache (WARP_CACHE_PATH), as on a fresh host.
#
#   scripts/offline/rehearse.sh [DIR=kit/rehearsal]
#
# Prints the wall time of every step and writes DIR/rehearsal.json; exit 0 when all of it worked.
# Needs PyPI (steps 1 and 2) and about 3 GB of disk.
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="$(cd "$HERE/../.." && pwd)"
R="$(mkdir -p "${1:-$REPO/kit/rehearsal}" && cd "${1:-$REPO/kit/rehearsal}" && pwd)"
BASE_PY="${BASE_PY:-python3}"
PYVER=$("$BASE_PY" -c 'import sys; print(f"{sys.version_info[0]}.{sys.version_info[1]}")')
GLIBC=$("$BASE_PY" -c 'import platform; print(platform.libc_ver()[1])')
# REUSE_KIT=1 keeps DIR/kit/parts and DIR/resolved from an earlier run (skips steps 1, ~8 minutes here).
if [ "${REUSE_KIT:-0}" != 1 ]; then rm -rf "$R/kit" "$R/resolved"; fi
rm -rf "$R/venv" "$R/site" "$R/work1" "$R/work2" "$R/out1" "$R/out2" "$R/policy" "$R/warp_cache"
: > "$R/timings.tsv"
now() { date +%s.%N; }
timed() {
  local name="$1" t
  shift
  t=$(now)
  echo "rehearse.sh: == $name" >&2
  "$@"
  printf '%s\t%s\n' "$name" "$(awk -v a="$t" -v b="$(now)" 'BEGIN { printf "%.1f", b - a }')" >> "$R/timings.tsv"
}

if [ "${REUSE_KIT:-0}" != 1 ] || [ ! -f "$R/kit/parts/manifest.json" ]; then
# This machine's virtualenv stands for the host: host_packages.txt's names, with torch and torchvision
# at the CPU builds it gets (the host's 3.12 versions may not exist for this Python).
mkdir -p "$R/resolved"
{ grep -v -E '^(#|torch==|torchvision==)' "$HERE/host_packages.txt" | sed 's/==.*//'; echo torch==2.13.0; echo torchvision==0.28.0; } \
  > "$R/resolved/host_packages.txt"
timed "resolve (Python $PYVER)" "$BASE_PY" "$HERE/resolve.py" --python "$PYVER" --max-glibc "$GLIBC" \
  --out "$R/resolved" --host "$R/resolved/host_packages.txt"
echo "rehearse.sh: Python $PYVER's kit differs from the host's (3.12) in:" >&2
diff <(grep -v '^#' "$HERE/kit_requirements.txt") <(grep -v '^#' "$R/resolved/kit_requirements.txt") | grep '^[<>]' >&2 || true
timed "build kit (Python $PYVER: download + pack)" bash "$HERE/build_kit.sh" "$R/kit" --python "$PYVER" \
  --max-glibc "$GLIBC" --requirements "$R/resolved/kit_requirements.txt"
rm -rf "$R/kit/wheels"
fi

host_standin() {
  "$BASE_PY" -m venv "$R/venv"
  "$R/venv/bin/pip" install -q --upgrade pip
  "$R/venv/bin/pip" install -q torch==2.13.0
  # The host's packages that the closure uses, at the resolved versions (torch and torchvision: the
  # CPU builds here); their own dependencies come along (those the kit carries are taken out below).
  grep -v -E '^(#|torch==|torchvision==)' "$R/resolved/kit_host_side.txt" > "$R/host_side.txt"
  echo "torchvision==0.28.0" >> "$R/host_side.txt"
  "$R/venv/bin/pip" install -q -c <(echo torch==2.13.0) -r "$R/host_side.txt"
  local extra
  extra=$("$R/venv/bin/python" - "$R/resolved/kit_requirements.txt" <<'PY'
import re, sys
from importlib import metadata
norm = lambda n: re.sub(r"[-_.]+", "-", n).lower()
kit = {norm(l.split("==")[0]) for l in open(sys.argv[1]) if l.strip() and not l.startswith("#")}
there = sorted(n for n in (norm(d.metadata["Name"]) for d in metadata.distributions()) if n in kit)
print(" ".join(there))
PY
  )
  if [ -n "$extra" ]; then
    # e.g. tzdata, a dependency of python-dateutil 4 that the host's (older) python-dateutil may lack, so
    # the kit carries it: out of the stand-in, so that the kit's copy is the one used.
    echo "rehearse.sh: the stand-in's dependencies brought $extra, which the kit carries: uninstalled" >&2
    "$R/venv/bin/pip" uninstall -q -y $extra
  fi
}
timed "host stand-in venv (torch 2.13.0 CPU + kit_host_side.txt)" host_standin

export WARP_CACHE_PATH="$R/warp_cache" PY="$R/venv/bin/python"
timed "install.sh (verify, reassemble, pip --no-index --target, 1-iteration CPU smoke)" \
  bash "$HERE/install.sh" "$R/kit/parts" --site "$R/site" --device cpu --smoke-envs 4

stage() {  # stage N MAX_ITERATIONS
  OMNISTAIR_SITE="$R/site" NUM_ENVS=8 DEVICE=cpu MAX_ITERATIONS="$2" POLICY_DIR="$R/policy" STAGE_WORK="$R/work$1" \
    EVAL_ARGS="--heights 0.05 0.14 --duration-s 1.0 --settle-s 0.2" BENCH_ARGS="--steps 4 --warmup 1 --chunk 2" \
    bash "$HERE/train_stage.sh" 30 "$R/out$1"
}
timed "train_stage.sh from scratch (2 iterations, 8 envs, compact, export, eval, bench)" stage 1 2
timed "promote stage 1 (first policy)" env PYTHONPATH="$R/site:$REPO" "$PY" -m omnistair.committed_policy \
  promote "$R/out1" --policy-dir "$R/policy" > "$R/promote1.json"
timed "train_stage.sh resumed (1 iteration)" stage 2 1
set +e
env PYTHONPATH="$R/site:$REPO" "$PY" -m omnistair.committed_policy promote "$R/out2" --policy-dir "$R/policy" \
  --dry-run > "$R/promote2.json"
rc=$?
set -e
[ "$rc" -le 1 ] || { echo "rehearse.sh: error: promote of stage 2 failed (exit $rc)" >&2; exit 1; }

"$BASE_PY" - "$R" <<'PY'
import json, sys
from pathlib import Path
r = Path(sys.argv[1])
m = json.loads((r / "kit/parts/manifest.json").read_text())
rec1, rec2 = (json.loads((r / f"out{i}/record.json").read_text()) for i in (1, 2))
s2 = rec2["stages"][-1]
assert rec1["iterations"] == 2 and rec1["stages"][0]["first_iteration"] == 0, rec1
assert len(rec2["stages"]) == 2 and s2["first_iteration"] == 2 and rec2["iterations"] == 3, rec2
assert rec2["env_steps"] == rec1["env_steps"] + s2["env_steps"]
rows = (r / "out2/terrain_levels.csv").read_text().splitlines()
assert [x.split(",")[0] for x in rows[1:]] == ["0", "1", "2"], rows
files = sorted(p.name for p in (r / "out2").iterdir())
assert len(files) <= 8 and all((r / "out2" / f).stat().st_size <= 16 << 20 for f in files), files
times = [ln.split("\t") for ln in (r / "timings.tsv").read_text().splitlines()]
out = {"python": m["python"], "wheels": len(m["wheels"]), "wheel_bytes": m["wheel_bytes"],
       "pruned_bytes": m["pruned_bytes"], "unpacked_bytes": m["unpacked_bytes"], "archive_bytes": m["archive_bytes"],
       "parts": len(m["parts"]), "part_bytes": m["part_bytes"], "pack_s": m["pack_s"], "compressor": m["compressor"],
       "steps_s": {k: float(v) for k, v in times}, "stage_timings_s": [rec1["stages"][0]["timings_s"], s2["timings_s"]],
       "checkpoint": rec2["checkpoint"], "out_files": files, "machine": rec2["gpu"],
       "promote_stage2": json.loads((r / "promote2.json").read_text())}
(r / "rehearsal.json").write_text(json.dumps(out, indent=1) + "\n")
MiB = 1 << 20
print(f"rehearse.sh: kit for Python {m['python']}: {len(m['wheels'])} wheels ({m['wheel_bytes'] / MiB:.1f} MiB), "
      f"{m['archive_bytes'] / MiB:.1f} MiB in {len(m['parts'])} parts of at most {m['part_bytes'] / MiB:.0f} MiB")
for k, v in times:
  print(f"rehearse.sh: {float(v):7.1f} s  {k}")
for i, rec in ((1, rec1), (2, rec2)):
  t = rec["stages"][-1]["timings_s"]
  print(f"rehearse.sh: stage {i} steps: " + ", ".join(f"{k} {v['s']:.1f} s" for k, v in t.items()))
print(f"rehearse.sh: checkpoint {rec2['checkpoint']['bytes']} bytes (Adam moments {rec2['checkpoint']['moments']}), "
      f"stage 2 not worse: {out['promote_stage2']['not_worse']}; on {rec2['gpu']}; ok")
PY
