#!/usr/bin/env bash
# Install the offline training kit on the host: verify the parts (size, sha256), reassemble, install
# with pip (no index, no dependencies) into a --target folder, register omnistair's mjlab tasks, print
# the versions, and run a one-iteration smoke of the stair task.
#
#   scripts/offline/install.sh DIR [--site SITE] [--device cuda|cpu|auto] [--smoke-envs N] [--no-smoke]
#
# DIR holds manifest.json and kit.tar.xz.partNN (build_kit.sh's DIR/parts). SITE (default
# $OMNISTAIR_SITE or /tmp/omnistair_site) is replaced. Afterwards run with
#   PYTHONPATH=SITE:REPO  (train_stage.sh does that when OMNISTAIR_SITE=SITE is set).
# A missing, cut-off or damaged part stops it before anything is written: one line on stderr, exit 2.
# The smoke uses --device cuda by default: on the GPU host a torch without CUDA is an error, not a CPU run.
set -uo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="$(cd "$HERE/../.." && pwd)"
PY="${PY:-python3}"
fail() { echo "install.sh: error: $*" >&2; exit 2; }
[ $# -ge 1 ] || fail "usage: scripts/offline/install.sh DIR [--site SITE] [--device cuda|cpu|auto] [--smoke-envs N] [--no-smoke]"
DIR="$1"; shift
SITE="${OMNISTAIR_SITE:-/tmp/omnistair_site}"
DEVICE=cuda
SMOKE_ENVS=64
SMOKE=1
while [ $# -gt 0 ]; do
  case "$1" in
    --site) SITE="${2:?}"; shift 2 ;;
    --device) DEVICE="${2:?}"; shift 2 ;;
    --smoke-envs) SMOKE_ENVS="${2:?}"; shift 2 ;;
    --no-smoke) SMOKE=0; shift ;;
    *) fail "unknown option $1" ;;
  esac
done
[ -d "$DIR" ] || fail "$DIR: no such kit folder"
now() { date +%s.%N; }
took() { awk -v a="$1" -v b="$(now)" 'BEGIN { printf "%.1f", b - a }'; }

t=$(now)
msg=$("$PY" "$HERE/kit.py" verify "$DIR" 2>&1) || fail "${msg#kit.py verify: error: }"
echo "install.sh: $msg ($(took "$t") s)"

set -e
t=$(now)
WHEELS="$SITE.wheels"
rm -rf "$SITE" "$WHEELS"
"$PY" "$HERE/kit.py" unpack "$DIR" "$WHEELS"
echo "install.sh: reassembled in $(took "$t") s"
t=$(now)
"$PY" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --disable-pip-version-check \
  --target "$SITE" "$WHEELS"/*.whl
rm -rf "$WHEELS"
"$PY" "$HERE/kit.py" register "$REPO/pyproject.toml" "$SITE"
echo "install.sh: pip install --no-index --no-deps --target $SITE in $(took "$t") s ($(du -sm "$SITE" | cut -f1) MiB)"
export PYTHONPATH="$SITE:$REPO${PYTHONPATH:+:$PYTHONPATH}"

t=$(now)
"$PY" - "$DIR/manifest.json" <<'PY'
import json, sys
from importlib import metadata
m = json.load(open(sys.argv[1]))
kit = [f"{w['name']}=={metadata.version(w['name'])}" for w in m["wheels"]]
print(f"install.sh: kit ({len(kit)}): " + " ".join(kit))
host = []
for n in ("torch", "numpy", "onnx", "onnxruntime", "numba", "tensorboard", "torchvision", "matplotlib", "scipy"):
  try:
    host.append(f"{n}=={metadata.version(n)}")
  except metadata.PackageNotFoundError:
    host.append(f"{n}: MISSING")
print("install.sh: host: " + " ".join(host))
import torch
gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "none"
print(f"install.sh: Python {sys.version.split()[0]}, torch {torch.__version__}, CUDA {torch.version.cuda}, GPU {gpu}")
PY
"$PY" "$HERE/kit.py" check-deps "$DIR" 2>&1 | sed 's/^kit.py check-deps: /install.sh: /' | tail -n 20
echo "install.sh: versions in $(took "$t") s"

if [ "$SMOKE" = 1 ]; then
  t=$(now)
  SMOKE_DIR="$SITE.smoke"
  rm -rf "$SMOKE_DIR"
  cd "$REPO"
  "$PY" -m omnistair.cli.main loco train --task Omnistair-Stairs-Unitree-G1 --num-envs "$SMOKE_ENVS" \
    --max-iterations 1 --device "$DEVICE" --log-dir "$SMOKE_DIR" --json > "$SMOKE_DIR.json" 2> "$SMOKE_DIR.log" || {
      tail -n 30 "$SMOKE_DIR.log" >&2; fail "the one-iteration smoke failed (log: $SMOKE_DIR.log)"; }
  echo "install.sh: smoke (1 iteration, $SMOKE_ENVS envs, --device $DEVICE, Warp's first compilation included) in $(took "$t") s: $(cat "$SMOKE_DIR.json")"
  rm -rf "$SMOKE_DIR"
fi
