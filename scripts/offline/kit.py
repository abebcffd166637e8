"""The offline kit: the wheels a training host lacks, in parts that fit its transfers.

A kit folder holds ``manifest.json`` and ``kit.tar.xz.partNN``: one xz-compressed tar of the wheels'
*contents* (wheels are zip files that xz cannot compress further; their contents shrink about 4x),
split into parts of at most ``--part-bytes`` each, with the size and SHA-256 of every part and of the
whole archive. A prune list (``prune.txt``) names files training never uses: ``drop`` leaves them out of
their wheels, ``stub`` puts :data:`STUB` in their place (a program that a library only probes with
``-version``), and the wheels' RECORD lines follow. On the host, ``unpack`` verifies every part,
streams the parts through xz and tar, and writes each wheel back as a (stored, uncompressed) zip file
that ``pip install --no-index --no-deps`` installs.

Standard library only: the host runs this before anything is installed.

  kit.py pack WHEELS_DIR KIT_DIR [--part-bytes N] [--prune FILE] [--python X.Y]
  kit.py verify KIT_DIR
  kit.py unpack KIT_DIR WHEELS_OUT
  kit.py register PYPROJECT SITE          # omnistair's dist-info (its mjlab.tasks entry point) in SITE
  kit.py check-deps KIT_DIR               # each kit wheel's requirements against what is importable
  kit.py part-bytes REPO                  # largest part that fits a transfer beside the repo's files

A problem is one line on stderr (``kit.py <command>: error: ...``) and exit code 2.
"""

from __future__ import annotations

import argparse
import fnmatch
import hashlib
import io
import json
import lzma
import re
import shutil
import subprocess
import sys
import tarfile
import threading
import time
import zipfile
from pathlib import Path

FORMAT = "omnistair-kit/1"
ARCHIVE = "kit.tar.xz"
MANIFEST = "manifest.json"
MIB = 1 << 20
TRANSFER_BYTES = 64 * MIB
"""The most one transfer to the host carries: the repo's files and one part."""
MAX_PART_BYTES = 40 * MIB
TRANSFER_MARGIN = 2 * MIB
XZ_PRESET = 6
CHUNK = 4 * MIB


class KitError(Exception):
  """A problem with the kit or its input: reported in one line, exit code 2."""


def normalize(name: str) -> str:
  """PEP 503 name: lower case, runs of '-', '_', '.' as one '-'."""
  return re.sub(r"[-_.]+", "-", name).lower()


def wheel_name_version(filename: str) -> tuple[str, str]:
  """(normalized distribution name, version) of a wheel file name."""
  parts = Path(filename).name[:-len(".whl")].split("-")
  if len(parts) < 5 or not filename.endswith(".whl"):
    raise KitError(f"{filename}: not a wheel file name (name-version-python-abi-platform.whl)")
  return normalize(parts[0]), parts[1]


def sha256_file(path: Path) -> str:
  h = hashlib.sha256()
  with open(path, "rb") as f:
    for block in iter(lambda: f.read(CHUNK), b""):
      h.update(block)
  return h.hexdigest()


# ---------------------------------------------------------------------------------------------- prune


STUB = b"""#!/bin/sh
# Left out of the omnistair offline kit (scripts/offline/prune.txt): this stand-in answers -version only.
if [ "$1" = "-version" ]; then echo "$(basename "$0"): left out of the omnistair offline kit"; exit 0; fi
echo "$0: left out of the omnistair offline kit (scripts/offline/prune.txt); install the real program" >&2
exit 127
"""
"""What a ``stub`` rule puts in place of a program: ``-version`` succeeds, anything else fails loudly."""
ACTIONS = ("drop", "stub")


def read_prune_rules(path: Path | None) -> list[dict]:
  """Rules ``ACTION DIST GLOB REASON...`` one a line (# comments): ACTION ``drop`` or ``stub`` for the
  files of wheel DIST that match GLOB."""
  if path is None:
    return []
  rules = []
  for n, line in enumerate(path.read_text().splitlines(), 1):
    line = line.split("#", 1)[0].strip()
    if not line:
      continue
    fields = line.split(None, 3)
    if len(fields) < 4 or fields[0] not in ACTIONS:
      raise KitError(f"{path}:{n}: a rule is 'drop|stub DIST GLOB REASON', got {line!r}")
    rules.append({"action": fields[0], "dist": normalize(fields[1]), "glob": fields[2], "reason": fields[3]})
  return rules


def pruned(dist: str, member: str, rules: list[dict]) -> dict | None:
  """The rule that drops ``member`` of wheel ``dist``, if any."""
  for r in rules:
    if r["dist"] == dist and fnmatch.fnmatchcase(member, r["glob"]):
      return r
  return None


def _record_digest(data: bytes) -> str:
  import base64

  return "sha256=" + base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()


def _record_after(record: bytes, dropped: set[str], stubbed: set[str]) -> bytes:
  """RECORD without the dropped files' lines, with the stubs' hashes and sizes."""
  out = []
  for ln in record.decode().splitlines(keepends=True):
    path = ln.split(",", 1)[0]
    if path in dropped:
      continue
    out.append(f"{path},{_record_digest(STUB)},{len(STUB)}\n" if path in stubbed else ln)
  return "".join(out).encode()


# ----------------------------------------------------------------------------------------------- pack


class _PartWriter(io.RawIOBase):
  """A write-only stream cut into files ``ARCHIVE.partNN`` of at most ``part_bytes`` each."""

  def __init__(self, folder: Path, part_bytes: int):
    self.folder, self.part_bytes = folder, part_bytes
    self.parts: list[dict] = []
    self.whole = hashlib.sha256()
    self.total = 0
    self._f = None

  def writable(self):
    return True

  def _next(self):
    self._close_part()
    name = f"{ARCHIVE}.part{len(self.parts) + 1:02d}"
    self._f = open(self.folder / name, "wb")
    self.parts.append({"file": name, "bytes": 0, "sha256": hashlib.sha256()})

  def _close_part(self):
    if self._f is not None:
      self._f.close()
      self._f = None
      self.parts[-1]["sha256"] = self.parts[-1]["sha256"].hexdigest()

  def write(self, b) -> int:
    b = memoryview(b)
    done = 0
    while done < len(b):
      if self._f is None or self.parts[-1]["bytes"] == self.part_bytes:
        self._next()
      part = self.parts[-1]
      n = min(len(b) - done, self.part_bytes - part["bytes"])
      chunk = b[done:done + n]
      self._f.write(chunk)
      part["sha256"].update(chunk)
      self.whole.update(chunk)
      part["bytes"] += n
      self.total += n
      done += n
    return len(b)

  def close(self):
    self._close_part()
    super().close()


def _write_tar(wheels: list[Path], rules: list[dict], out, stats: list[dict]) -> None:
  """The tar of the wheels' contents (``wheels/<wheel file>/<member>``, members in wheel order)."""
  with tarfile.open(fileobj=out, mode="w|", format=tarfile.PAX_FORMAT) as tar:
    for whl in wheels:
      dist, version = wheel_name_version(whl.name)
      entry = {"file": whl.name, "name": dist, "version": version, "bytes": whl.stat().st_size,
               "sha256": sha256_file(whl), "pruned": [], "stubbed": [], "pruned_bytes": 0, "unpacked_bytes": 0}
      with zipfile.ZipFile(whl) as zf:
        infos = [i for i in zf.infolist() if not i.is_dir()]
        rule = {i.filename: pruned(dist, i.filename, rules) for i in infos}
        dropped = {f for f, r in rule.items() if r and r["action"] == "drop"}
        stubbed = {f for f, r in rule.items() if r and r["action"] == "stub"}
        for i in infos:
          if rule[i.filename]:
            entry["pruned" if i.filename in dropped else "stubbed"].append(i.filename)
            entry["pruned_bytes"] += i.file_size
            if i.filename in dropped:
              continue
          ti = tarfile.TarInfo(f"wheels/{whl.name}/{i.filename}")
          mode = (i.external_attr >> 16) & 0o7777
          ti.mode = mode or 0o644
          ti.mtime = int(time.mktime(i.date_time + (0, 0, -1)))
          if i.filename in stubbed:
            ti.mode = 0o755
            ti.size = len(STUB)
            tar.addfile(ti, io.BytesIO(STUB))
          elif i.filename.endswith(".dist-info/RECORD") and (dropped or stubbed):
            data = _record_after(zf.read(i), dropped, stubbed)
            ti.size = len(data)
            tar.addfile(ti, io.BytesIO(data))
          else:
            ti.size = i.file_size
            with zf.open(i) as src:
              tar.addfile(ti, src)
          entry["unpacked_bytes"] += ti.size
      stats.append(entry)


def _compress(source, sink, preset: int) -> str:
  """xz-compress ``source(stream)`` into ``sink``: the xz program on all cores when there is one, else lzma."""
  xz = shutil.which("xz")
  if xz is None:
    comp = lzma.LZMACompressor(format=lzma.FORMAT_XZ, preset=preset)

    class _Sink(io.RawIOBase):
      def writable(self):
        return True

      def write(self, b):
        sink.write(comp.compress(bytes(b)))
        return len(b)

    s = _Sink()
    source(s)
    sink.write(comp.flush())
    return f"python lzma -{preset}"
  proc = subprocess.Popen([xz, f"-{preset}", "-T0", "-c"], stdin=subprocess.PIPE, stdout=subprocess.PIPE)
  errors: list[BaseException] = []

  def feed():
    try:
      source(proc.stdin)
    except BaseException as e:  # noqa: BLE001  (re-raised in the caller's thread)
      errors.append(e)
    finally:
      proc.stdin.close()

  t = threading.Thread(target=feed)
  t.start()
  for block in iter(lambda: proc.stdout.read(CHUNK), b""):
    sink.write(block)
  t.join()
  if proc.wait() != 0:
    raise KitError(f"xz exited with {proc.returncode}")
  if errors:
    raise errors[0]
  return f"xz -{preset} -T0"


def pack(wheels_dir: Path, kit_dir: Path, part_bytes: int = MAX_PART_BYTES, prune: Path | None = None,
         python: str | None = None, preset: int = XZ_PRESET) -> dict:
  """Write the kit of every wheel in ``wheels_dir`` to ``kit_dir`` (its old parts are removed); the manifest."""
  if part_bytes <= 0:
    raise KitError(f"--part-bytes must be > 0, got {part_bytes}")
  wheels = sorted(wheels_dir.glob("*.whl"))
  if not wheels:
    raise KitError(f"{wheels_dir}: no wheels")
  names = [wheel_name_version(w.name)[0] for w in wheels]
  twice = sorted({n for n in names if names.count(n) > 1})
  if twice:
    raise KitError(f"{wheels_dir}: more than one wheel of {', '.join(twice)}")
  rules = read_prune_rules(prune)
  kit_dir.mkdir(parents=True, exist_ok=True)
  for old in list(kit_dir.glob(f"{ARCHIVE}.part*")) + [kit_dir / MANIFEST]:
    old.unlink(missing_ok=True)
  stats: list[dict] = []
  t0 = time.time()
  parts = _PartWriter(kit_dir, part_bytes)
  how = _compress(lambda out: _write_tar(wheels, rules, out, stats), parts, preset)
  parts.close()
  for r in rules:
    if not any(pruned(e["name"], f, [r]) for e in stats for f in e["pruned"] + e["stubbed"]):
      raise KitError(f"prune rule '{r['action']} {r['dist']} {r['glob']}' matched no file (stale rule, or its "
                     f"wheel is not in the kit)")
  manifest = {
    "format": FORMAT, "python": python, "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    "compressor": how, "pack_s": round(time.time() - t0, 1),
    "archive": ARCHIVE, "archive_bytes": parts.total, "archive_sha256": parts.whole.hexdigest(),
    "unpacked_bytes": sum(e["unpacked_bytes"] for e in stats),
    "wheel_bytes": sum(e["bytes"] for e in stats),
    "pruned_bytes": sum(e["pruned_bytes"] for e in stats),
    "part_bytes": part_bytes, "parts": parts.parts,
    "prune_rules": rules, "wheels": stats,
  }
  (kit_dir / MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n")
  return manifest


# --------------------------------------------------------------------------------------- verify, unpack


def read_manifest(kit_dir: Path) -> dict:
  p = kit_dir / MANIFEST
  if not p.is_file():
    raise KitError(f"{p}: missing (a kit folder holds {MANIFEST} and {ARCHIVE}.partNN)")
  try:
    m = json.loads(p.read_text())
  except (ValueError, UnicodeDecodeError) as e:
    raise KitError(f"{p}: not JSON ({e}); damaged transfer?") from e
  if not isinstance(m, dict) or m.get("format") != FORMAT or not isinstance(m.get("parts"), list):
    raise KitError(f"{p}: not a {FORMAT} manifest")
  return m


def verify(kit_dir: Path) -> dict:
  """The manifest, after checking every part's presence, size and SHA-256 (KitError on the first problem)."""
  m = read_manifest(kit_dir)
  n = len(m["parts"])
  for k, part in enumerate(m["parts"], 1):
    p = kit_dir / part["file"]
    if not p.is_file():
      raise KitError(f"part {k} of {n} ({part['file']}) is missing from {kit_dir}")
    size = p.stat().st_size
    if size != part["bytes"]:
      raise KitError(f"part {k} of {n} ({part['file']}) has {size} bytes, the manifest says {part['bytes']} "
                     f"(cut-off transfer?)")
    digest = sha256_file(p)
    if digest != part["sha256"]:
      raise KitError(f"part {k} of {n} ({part['file']}) is damaged: sha256 {digest[:16]}... is not the "
                     f"manifest's {part['sha256'][:16]}...")
  extra = sorted(set(x.name for x in kit_dir.glob(f"{ARCHIVE}.part*")) - {p["file"] for p in m["parts"]})
  if extra:
    raise KitError(f"{kit_dir}: parts not in the manifest: {', '.join(extra)} (parts of another kit?)")
  return m


class _Concat(io.RawIOBase):
  """The parts read back to back as one stream, hashed on the way."""

  def __init__(self, files: list[Path]):
    self.files, self.f, self.hash = list(files), None, hashlib.sha256()

  def readable(self):
    return True

  def readinto(self, b):
    while True:
      if self.f is None:
        if not self.files:
          return 0
        self.f = open(self.files.pop(0), "rb")
      n = self.f.readinto(b)
      if n:
        self.hash.update(memoryview(b)[:n])
        return n
      self.f.close()
      self.f = None


def _decompressed(source: _Concat):
  """A readable stream of the decompressed archive (the xz program with all cores, else lzma)."""
  xz = shutil.which("xz")
  if xz is None:
    return lzma.LZMAFile(io.BufferedReader(source, CHUNK)), None
  proc = subprocess.Popen([xz, "-d", "-T0", "-c"], stdin=subprocess.PIPE, stdout=subprocess.PIPE)

  def feed():
    try:
      shutil.copyfileobj(source, proc.stdin, CHUNK)
    except BrokenPipeError:
      pass
    finally:
      proc.stdin.close()

  t = threading.Thread(target=feed, daemon=True)
  t.start()
  return proc.stdout, (proc, t)


def unpack(kit_dir: Path, out_dir: Path) -> dict:
  """Verify the parts and write every wheel of the kit to ``out_dir``; {wheels, bytes, seconds}."""
  t0 = time.time()
  m = verify(kit_dir)
  t_verify = time.time() - t0
  out_dir.mkdir(parents=True, exist_ok=True)
  source = _Concat([kit_dir / p["file"] for p in m["parts"]])
  stream, proc = _decompressed(source)
  written: dict[str, int] = {}
  current, zf = None, None
  try:
    with tarfile.open(fileobj=stream, mode="r|") as tar:
      for ti in tar:
        parts = ti.name.split("/", 2)
        if len(parts) != 3 or parts[0] != "wheels" or not ti.isfile() or ".." in Path(parts[2]).parts:
          raise KitError(f"{ARCHIVE}: unexpected member {ti.name!r}")
        whl, member = parts[1], parts[2]
        if whl != current:
          if zf is not None:
            zf.close()
          if whl in written:
            raise KitError(f"{ARCHIVE}: members of {whl} are not together")
          current, zf = whl, zipfile.ZipFile(out_dir / whl, "w", zipfile.ZIP_STORED, allowZip64=True)
          written[whl] = 0
        zi = zipfile.ZipInfo(member, time.localtime(max(ti.mtime, 315705600))[:6])  # not before 1980
        zi.external_attr = (0o100000 | (ti.mode & 0o7777)) << 16
        with tar.extractfile(ti) as src, zf.open(zi, "w", force_zip64=ti.size > 0x7FFFFFFF) as dst:
          shutil.copyfileobj(src, dst, CHUNK)
        written[whl] += ti.size
  except (tarfile.TarError, lzma.LZMAError, EOFError) as e:
    raise KitError(f"{ARCHIVE}: cannot be read back ({type(e).__name__}: {e})") from e
  finally:
    if zf is not None:
      zf.close()
    if proc is not None:
      p, t = proc
      stream.close()
      t.join()
      if p.wait() != 0:
        raise KitError(f"{ARCHIVE}: xz -d exited with {p.returncode} (damaged archive?)")
  if source.hash.hexdigest() != m["archive_sha256"]:
    raise KitError(f"{ARCHIVE}: the reassembled archive's sha256 is not the manifest's")
  want = {w["file"] for w in m["wheels"]}
  if set(written) != want:
    raise KitError(f"{ARCHIVE}: wheels {sorted(want ^ set(written))} differ from the manifest")
  return {"wheels": len(written), "bytes": sum(written.values()), "verify_s": round(t_verify, 2),
          "unpack_s": round(time.time() - t0 - t_verify, 2)}


# ------------------------------------------------------------------------------------ host-side helpers


def register(pyproject: Path, site: Path) -> Path:
  """Write the project's dist-info (METADATA, entry points) into ``site``, as an install would.

  mjlab finds omnistair's tasks through the ``mjlab.tasks`` entry point; the package itself is
  imported from the repo (on PYTHONPATH), so nothing else is copied.
  """
  import tomllib

  project = tomllib.loads(pyproject.read_text())["project"]
  name, version = project["name"], project["version"]
  di = site / f"{name.replace('-', '_')}-{version}.dist-info"
  di.mkdir(parents=True, exist_ok=True)
  (di / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n")
  groups = dict(project.get("entry-points", {}))
  if project.get("scripts"):
    groups["console_scripts"] = project["scripts"]
  (di / "entry_points.txt").write_text("".join(
    f"[{g}]\n" + "".join(f"{k} = {v}\n" for k, v in eps.items()) + "\n" for g, eps in groups.items()))
  (di / "INSTALLER").write_text("omnistair-kit\n")
  listed = ("METADATA", "entry_points.txt", "INSTALLER", "RECORD")
  (di / "RECORD").write_text("".join(f"{di.name}/{f},,\n" for f in listed))
  return di


def check_deps(kit_dir: Path) -> list[str]:
  """Requirements of the kit's wheels that the importable distributions (kit + host) do not meet."""
  from importlib import metadata

  from packaging.requirements import Requirement

  problems = []
  for w in read_manifest(kit_dir)["wheels"]:
    try:
      reqs = metadata.requires(w["name"]) or []
    except metadata.PackageNotFoundError:
      problems.append(f"{w['name']} {w['version']}: not installed")
      continue
    for text in reqs:
      r = Requirement(text)
      if r.marker is not None and not r.marker.evaluate({"extra": ""}):
        continue
      try:
        have = metadata.version(r.name)
      except metadata.PackageNotFoundError:
        problems.append(f"{w['name']} needs {r}: not installed")
        continue
      if r.specifier and not r.specifier.contains(have, prereleases=True):
        problems.append(f"{w['name']} needs {r}: {have} is installed")
  return problems


def travelling_bytes(repo: Path) -> int:
  """Bytes of the files a transfer carries from ``repo``: tracked files and untracked ones git does not ignore."""
  out = subprocess.run(["git", "-C", str(repo), "ls-files", "-z", "-c", "-o", "--exclude-standard"],
                       check=True, capture_output=True).stdout
  total = 0
  for rel in set(out.decode().split("\0")) - {""}:
    p = repo / rel
    if p.is_file() and not p.is_symlink():
      total += p.stat().st_size
  return total


def part_bytes_for(repo: Path) -> tuple[int, int]:
  """(part size, repo bytes): the largest part, at most 40 MiB, that travels beside the repo in one transfer."""
  tree = travelling_bytes(repo)
  part = min(MAX_PART_BYTES, TRANSFER_BYTES - TRANSFER_MARGIN - tree) // MIB * MIB
  if part < MIB:
    raise KitError(f"{repo}: its {tree / MIB:.1f} MiB of files leave no room for a part in a "
                   f"{TRANSFER_BYTES // MIB} MiB transfer")
  return part, tree


def main(argv: list[str] | None = None) -> int:
  ap = argparse.ArgumentParser(prog="kit.py", description=__doc__.split("\n\n")[0])
  sub = ap.add_subparsers(dest="command", required=True)
  p = sub.add_parser("pack", help="wheels -> parts + manifest")
  p.add_argument("wheels", type=Path)
  p.add_argument("kit", type=Path)
  p.add_argument("--part-bytes", type=int, default=MAX_PART_BYTES)
  p.add_argument("--prune", type=Path)
  p.add_argument("--python")
  p.add_argument("--preset", type=int, default=XZ_PRESET)
  p = sub.add_parser("verify", help="check every part's size and sha256")
  p.add_argument("kit", type=Path)
  p = sub.add_parser("unpack", help="verify, reassemble, write the wheels")
  p.add_argument("kit", type=Path)
  p.add_argument("out", type=Path)
  p = sub.add_parser("register", help="the project's dist-info into a --target folder")
  p.add_argument("pyproject", type=Path)
  p.add_argument("site", type=Path)
  p = sub.add_parser("check-deps", help="requirements of the kit's wheels that are not met")
  p.add_argument("kit", type=Path)
  p = sub.add_parser("part-bytes", help="largest part that travels beside REPO's files")
  p.add_argument("repo", type=Path)
  a = ap.parse_args(argv)
  try:
    if a.command == "pack":
      m = pack(a.wheels, a.kit, a.part_bytes, a.prune, a.python, a.preset)
      print(f"kit.py pack: {len(m['wheels'])} wheels ({m['wheel_bytes'] / MIB:.1f} MiB), "
            f"{m['unpacked_bytes'] / MIB:.1f} MiB unpacked after pruning {m['pruned_bytes'] / MIB:.1f} MiB, "
            f"{m['archive_bytes'] / MIB:.1f} MiB compressed ({m['compressor']}, {m['pack_s']} s) in "
            f"{len(m['parts'])} parts of at most {a.part_bytes / MIB:.1f} MiB -> {a.kit}", file=sys.stderr)
    elif a.command == "verify":
      m = verify(a.kit)
      print(f"kit.py verify: {len(m['parts'])} parts, {m['archive_bytes']} bytes, sha256 ok", file=sys.stderr)
    elif a.command == "unpack":
      r = unpack(a.kit, a.out)
      print(f"kit.py unpack: {r['wheels']} wheels, {r['bytes'] / MIB:.1f} MiB -> {a.out} "
            f"(verify {r['verify_s']} s, reassemble {r['unpack_s']} s)", file=sys.stderr)
    elif a.command == "register":
      print(f"kit.py register: {register(a.pyproject, a.site)}", file=sys.stderr)
    elif a.command == "check-deps":
      problems = check_deps(a.kit)
      for x in problems:
        print(f"kit.py check-deps: warning: {x}", file=sys.stderr)
      print(f"kit.py check-deps: {len(problems)} unmet requirements", file=sys.stderr)
    elif a.command == "part-bytes":
      part, tree = part_bytes_for(a.repo)
      print(f"kit.py part-bytes: the repo's files take {tree / MIB:.1f} MiB of a {TRANSFER_BYTES // MIB} MiB "
            f"transfer; parts of {part // MIB} MiB", file=sys.stderr)
      print(part)
  except (KitError, OSError) as e:
    print(f"kit.py {a.command}: error: {e}", file=sys.stderr)
    return 2
  return 0


if __name__ == "__main__":
  sys.exit(main())
