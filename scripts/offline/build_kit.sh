#!/usr/bin/env bash
# Build the offline training kit: the wheels of scripts/offline/kit_requirements.txt for the host's
# Python and platform (no torch: the host has it), without the files of prune.txt, as one xz-compressed
# tar split into parts that travel beside the repo's files in one transfer each, with a manifest.
#
#   scripts/offline/build_kit.sh DIR [--python 3.12] [--part-mib N] [--requirements FILE]
#
# FILE (default scripts/offline/kit_requirements.txt, resolved for the host's Python 3.12): NAME==VERSION
# lines from resolve.py; for another Python resolve its own (`resolve.py --python X.Y --out D`).
# DIR/wheels: the downloaded wheels (stay here); DIR/parts: manifest.json and kit.tar.xz.partNN (what
# travels). The part size defaults to the largest that fits a 64 MiB transfer beside the files the
# repo sends (tracked files and untracked ones git does not ignore), at most 40 MiB (kit.py part-bytes).
# Put DIR under kit/ (ignored through .git/info/exclude) so that the wheels never travel or get committed.
# Needs PyPI (pip download); the downloads skip pip's configuration files, so only PyPI is asked.
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="$(cd "$HERE/../.." && pwd)"
PY="${PY:-python3}"
usage() { echo "usage: scripts/offline/build_kit.sh DIR [--python X.Y] [--part-mib N] [--max-glibc 2.N] [--requirements FILE]" >&2; exit 2; }
[ $# -ge 1 ] || usage
DIR="$1"; shift
PYVER=3.12
PART_MIB=""
GLIBC=2.34
REQS="$HERE/kit_requirements.txt"
while [ $# -gt 0 ]; do
  case "$1" in
    --python) PYVER="${2:?}"; shift 2 ;;
    --part-mib) PART_MIB="${2:?}"; shift 2 ;;
    --max-glibc) GLIBC="${2:?}"; shift 2 ;;
    --requirements) REQS="${2:?}"; shift 2 ;;
    *) usage ;;
  esac
done
case "$PYVER" in 3.[0-9]|3.[0-9][0-9]) ;; *) echo "build_kit.sh: error: --python $PYVER: give major.minor, e.g. 3.12" >&2; exit 2 ;; esac
ABI="cp${PYVER/./}"
[ -f "$REQS" ] || { echo "build_kit.sh: error: $REQS: no such requirements file" >&2; exit 2; }
mkdir -p "$DIR/wheels"
t0=$(date +%s.%N)

PLATFORMS=()
for ((n=${GLIBC#2.}; n>=5; n--)); do PLATFORMS+=(--platform "manylinux_2_${n}_x86_64"); done
PLATFORMS+=(--platform manylinux2014_x86_64 --platform manylinux2010_x86_64 --platform manylinux1_x86_64)
# Wheels of another version or Python left from an earlier build would be packed too: start clean.
rm -f "$DIR"/wheels/*.whl
PIP_CONFIG_FILE=/dev/null PIP_FIND_LINKS= PIP_EXTRA_INDEX_URL= PIP_CONSTRAINT= \
  "$PY" -m pip download -q --no-deps --only-binary=:all: --python-version "$PYVER" --implementation cp \
  --abi "$ABI" --abi abi3 --abi none "${PLATFORMS[@]}" -d "$DIR/wheels" -r "$REQS"
t1=$(date +%s.%N)

# Exactly one wheel per line of kit_requirements.txt, at its version.
"$PY" - "$REQS" "$DIR/wheels" <<'PY'
import re, sys
from pathlib import Path
norm = lambda n: re.sub(r"[-_.]+", "-", n).lower()
want = {}
for ln in Path(sys.argv[1]).read_text().splitlines():
  ln = ln.split("#", 1)[0].strip()
  if ln:
    n, v = ln.split("==")
    want[norm(n)] = v
have = {}
for w in Path(sys.argv[2]).glob("*.whl"):
  n, v = w.name.split("-")[:2]
  have.setdefault(norm(n), []).append(v)
bad = [f"{n}=={v} (got {have.get(n)})" for n, v in want.items() if have.get(n) != [v]]
bad += [f"{n} (not in kit_requirements.txt)" for n in have if n not in want]
if bad:
  sys.exit("build_kit.sh: error: wheels do not match kit_requirements.txt: " + ", ".join(bad))
PY

if [ -z "$PART_MIB" ]; then
  PART_BYTES=$("$PY" "$HERE/kit.py" part-bytes "$REPO")
else
  PART_BYTES=$((PART_MIB * 1048576))
fi
"$PY" "$HERE/kit.py" pack "$DIR/wheels" "$DIR/parts" --part-bytes "$PART_BYTES" --prune "$HERE/prune.txt" --python "$PYVER"
t2=$(date +%s.%N)
"$PY" - "$DIR/parts/manifest.json" "$t0" "$t1" "$t2" <<'PY'
import json, sys
m = json.load(open(sys.argv[1]))
t0, t1, t2 = map(float, sys.argv[2:5])
MiB = 1 << 20
print(f"build_kit.sh: Python {m['python']}: {len(m['wheels'])} wheels, {m['wheel_bytes'] / MiB:.1f} MiB as wheels, "
      f"{m['archive_bytes'] / MiB:.1f} MiB packed in {len(m['parts'])} parts of at most {m['part_bytes'] / MiB:.0f} MiB; "
      f"download {t1 - t0:.0f} s, pack {t2 - t1:.0f} s")
for p in m["parts"]:
  print(f"  {p['file']}  {p['bytes'] / MiB:6.2f} MiB  sha256 {p['sha256'][:16]}")
PY
