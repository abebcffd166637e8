"""The offline kit (scripts/offline/kit.py, install.sh): pack, split, manifest, verify, reassemble, prune,
on small fake wheels; and a slow test that training never touches the files prune.txt leaves out."""

import fnmatch
import hashlib
import importlib.util
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
OFFLINE = REPO / "scripts" / "offline"
_spec = importlib.util.spec_from_file_location("offline_kit", OFFLINE / "kit.py")
kit = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(kit)


def _wheel(folder: Path, name: str, version: str, files: dict[str, bytes], executable=()) -> Path:
  """A wheel with ``files``, its dist-info and a RECORD line for every file."""
  di = f"{name}-{version}.dist-info"
  files = {**files, f"{di}/METADATA": f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n".encode(),
           f"{di}/WHEEL": b"Wheel-Version: 1.0\nRoot-Is-Purelib: true\nTag: py3-none-any\n"}
  record = "".join(f"{k},sha256={hashlib.sha256(v).hexdigest()},{len(v)}\n" for k, v in files.items())
  files[f"{di}/RECORD"] = (record + f"{di}/RECORD,,\n").encode()
  path = folder / f"{name}-{version}-py3-none-any.whl"
  with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
    for k, v in files.items():
      zi = zipfile.ZipInfo(k, (2024, 5, 6, 7, 8, 10))
      zi.external_attr = (0o100755 if k in executable else 0o100644) << 16
      z.writestr(zi, v)
  return path


def _contents(whl: Path) -> dict[str, tuple[bytes, int]]:
  with zipfile.ZipFile(whl) as z:
    return {i.filename: (z.read(i), (i.external_attr >> 16) & 0o777) for i in z.infolist()}


@pytest.fixture
def wheels(tmp_path):
  d = tmp_path / "wheels"
  d.mkdir()
  rng = __import__("random").Random(3)
  noise = lambda n: bytes(rng.getrandbits(8) for _ in range(n))  # incompressible: several parts
  _wheel(d, "alpha", "1.0", {"alpha/__init__.py": b"X = 1\n", "alpha/data.bin": noise(40_000)})
  _wheel(d, "beta_pkg", "2.3.post1", {"beta_pkg/__init__.py": b"", "beta_pkg/bin/tool": noise(30_000),
                                      "beta_pkg/bin/lib.so": noise(5_000), "beta_pkg/core.py": b"def f(): pass\n"},
         executable={"beta_pkg/bin/tool"})
  _wheel(d, "gamma", "0.1", {"gamma.py": b"print('g')\n" * 100})
  return d


@pytest.fixture(params=["xz program", "python lzma"])
def compressor(request, monkeypatch):
  if request.param == "python lzma":
    monkeypatch.setattr(kit.shutil, "which", lambda name: None)
  elif kit.shutil.which("xz") is None:
    pytest.skip("no xz program on this machine")
  return request.param


def test_pack_splits_into_bounded_parts_and_unpack_gives_back_every_file(wheels, tmp_path, compressor):
  m = kit.pack(wheels, tmp_path / "kit", part_bytes=16 * 1024, python="3.12")
  parts = m["parts"]
  assert len(parts) >= 4  # ~75 kB of incompressible data in 16 KiB parts
  assert all(p["bytes"] == 16 * 1024 for p in parts[:-1]) and 0 < parts[-1]["bytes"] <= 16 * 1024
  assert sum(p["bytes"] for p in parts) == m["archive_bytes"]
  for p in parts:
    data = (tmp_path / "kit" / p["file"]).read_bytes()
    assert len(data) == p["bytes"] and hashlib.sha256(data).hexdigest() == p["sha256"]
  assert m["compressor"].startswith("python lzma" if compressor == "python lzma" else "xz ")
  assert [w["name"] for w in m["wheels"]] == ["alpha", "beta-pkg", "gamma"]
  r = kit.unpack(tmp_path / "kit", tmp_path / "out")
  assert r["wheels"] == 3
  for whl in sorted(wheels.glob("*.whl")):
    back = tmp_path / "out" / whl.name
    assert _contents(back) == _contents(whl)  # bytes and permission bits (the tool stays executable)
    with zipfile.ZipFile(back) as z:
      assert {i.compress_type for i in z.infolist()} == {zipfile.ZIP_STORED}


def test_pruned_files_are_dropped_or_stubbed_with_their_record_lines(wheels, tmp_path):
  rules = tmp_path / "prune.txt"
  rules.write_text("# comment\ndrop beta-pkg  beta_pkg/bin/*.so  not used\nstub beta_pkg beta_pkg/bin/tool  probed\n")
  m = kit.pack(wheels, tmp_path / "kit", part_bytes=1 << 20, prune=rules)
  beta = next(w for w in m["wheels"] if w["name"] == "beta-pkg")
  assert beta["pruned"] == ["beta_pkg/bin/lib.so"] and beta["stubbed"] == ["beta_pkg/bin/tool"]
  assert beta["pruned_bytes"] == 35_000 and m["pruned_bytes"] == 35_000
  kit.unpack(tmp_path / "kit", tmp_path / "out")
  orig = _contents(next(wheels.glob("beta_pkg-*.whl")))
  back = _contents(next((tmp_path / "out").glob("beta_pkg-*.whl")))
  assert set(orig) - set(back) == {"beta_pkg/bin/lib.so"}
  assert back["beta_pkg/bin/tool"] == (kit.STUB, 0o755)
  record = back["beta_pkg-2.3.post1.dist-info/RECORD"][0].decode().splitlines()
  assert not any(ln.startswith("beta_pkg/bin/lib.so,") for ln in record)
  assert f"beta_pkg/bin/tool,{kit._record_digest(kit.STUB)},{len(kit.STUB)}" in record
  assert any(ln.startswith("beta_pkg/core.py,sha256=") for ln in record)
  for k in set(back) - {"beta_pkg-2.3.post1.dist-info/RECORD", "beta_pkg/bin/tool"}:
    assert back[k] == orig[k]
  alpha = next((tmp_path / "out").glob("alpha-*.whl"))
  assert _contents(alpha) == _contents(next(wheels.glob("alpha-*.whl")))


def test_the_stub_answers_version_and_fails_loudly_otherwise(tmp_path):
  stub = tmp_path / "ffmpeg-linux"
  stub.write_bytes(kit.STUB)
  stub.chmod(0o755)
  ok = subprocess.run([str(stub), "-version"], capture_output=True, text=True)
  assert ok.returncode == 0 and "left out of the omnistair offline kit" in ok.stdout
  bad = subprocess.run([str(stub), "-i", "x.mp4", "y.mp4"], capture_output=True, text=True)
  assert bad.returncode == 127 and "install the real program" in bad.stderr


def test_a_prune_rule_that_matches_nothing_is_an_error(wheels, tmp_path):
  rules = tmp_path / "prune.txt"
  rules.write_text("drop beta-pkg  beta_pkg/examples/*  gone\n")
  with pytest.raises(kit.KitError, match="matched no file"):
    kit.pack(wheels, tmp_path / "kit", prune=rules)


def test_two_versions_of_one_wheel_are_an_error(wheels, tmp_path):
  _wheel(wheels, "gamma", "0.2", {"gamma.py": b""})
  with pytest.raises(kit.KitError, match="more than one wheel of gamma"):
    kit.pack(wheels, tmp_path / "kit")


def _verify(folder):
  return subprocess.run([sys.executable, str(OFFLINE / "kit.py"), "verify", str(folder)], capture_output=True,
                        text=True)


@pytest.mark.parametrize("damage, message", [
  ("remove", r"part 2 of \d+ \(kit.tar.xz.part02\) is missing"),
  ("truncate", r"part 2 of \d+ \(kit.tar.xz.part02\) has 1000 bytes, the manifest says 16384"),
  ("flip", r"part 2 of \d+ \(kit.tar.xz.part02\) is damaged: sha256"),
])
def test_a_missing_cut_off_or_damaged_part_fails_in_one_line(wheels, tmp_path, damage, message):
  k = tmp_path / "kit"
  kit.pack(wheels, k, part_bytes=16 * 1024)
  assert _verify(k).returncode == 0
  p = k / "kit.tar.xz.part02"
  data = p.read_bytes()
  if damage == "remove":
    p.unlink()
  elif damage == "truncate":
    p.write_bytes(data[:1000])
  else:
    p.write_bytes(data[:500] + bytes([data[500] ^ 1]) + data[501:])
  r = _verify(k)
  assert r.returncode == 2
  lines = r.stderr.strip().splitlines()
  assert len(lines) == 1 and lines[0].startswith("kit.py verify: error: ")
  assert __import__("re").search(message, lines[0]), lines[0]
  with pytest.raises(kit.KitError):
    kit.unpack(k, tmp_path / "out")
  assert not (tmp_path / "out").exists()  # stopped before writing anything


def test_a_missing_manifest_or_a_stray_part_is_an_error(wheels, tmp_path):
  k = tmp_path / "kit"
  kit.pack(wheels, k, part_bytes=16 * 1024)
  (k / "kit.tar.xz.part99").write_bytes(b"x")
  with pytest.raises(kit.KitError, match="parts not in the manifest: kit.tar.xz.part99"):
    kit.verify(k)
  (k / "manifest.json").unlink()
  with pytest.raises(kit.KitError, match="manifest.json: missing"):
    kit.verify(k)


def _install(kit_dir, site, *extra):
  env = {**os.environ, "PY": sys.executable}
  return subprocess.run(["bash", str(OFFLINE / "install.sh"), str(kit_dir), "--site", str(site), *extra],
                        capture_output=True, text=True, env=env)


def test_install_sh_stops_in_one_line_on_a_missing_part(wheels, tmp_path):
  k = tmp_path / "kit"
  kit.pack(wheels, k, part_bytes=16 * 1024)
  (k / "kit.tar.xz.part03").unlink()
  r = _install(k, tmp_path / "site", "--no-smoke")
  assert r.returncode == 2
  assert r.stderr.strip().splitlines() == [r.stderr.strip()]
  assert r.stderr.startswith("install.sh: error: part 3 of ") and "is missing" in r.stderr
  assert not (tmp_path / "site").exists()


def test_install_sh_installs_the_kit_with_pip_and_registers_omnistair(wheels, tmp_path):
  k = tmp_path / "kit"
  kit.pack(wheels, k, part_bytes=16 * 1024)
  site = tmp_path / "site"
  r = _install(k, site, "--no-smoke")
  assert r.returncode == 0, r.stderr
  assert (site / "alpha" / "data.bin").stat().st_size == 40_000
  assert os.access(site / "beta_pkg" / "bin" / "tool", os.X_OK)
  assert "install.sh: kit (3): alpha==1.0 beta-pkg==2.3.post1 gamma==0.1" in r.stdout
  from importlib import metadata

  eps = [ep for d in metadata.distributions(path=[str(site)]) for ep in d.entry_points if ep.group == "mjlab.tasks"]
  assert [(ep.name, ep.value) for ep in eps] == [("omnistair", "omnistair.tasks")]


def test_the_part_size_leaves_room_for_the_repo_in_one_transfer(monkeypatch):
  MiB = 1 << 20
  for tree, part in ((21 * MiB, 40 * MiB), (30.5 * MiB, 31 * MiB), (60 * MiB, 2 * MiB)):
    monkeypatch.setattr(kit, "travelling_bytes", lambda repo, t=tree: int(t))
    assert kit.part_bytes_for(REPO) == (part, int(tree))
    assert part + tree <= 64 * MiB - 2 * MiB
  monkeypatch.setattr(kit, "travelling_bytes", lambda repo: 62 * MiB)
  with pytest.raises(kit.KitError, match="leave no room"):
    kit.part_bytes_for(REPO)


def test_the_kit_lists_are_consistent():
  """kit_requirements.txt carries nothing the host has, and one version of each distribution."""
  norm = kit.normalize
  def lines(f):
    stripped = (ln.split("#")[0].strip() for ln in (OFFLINE / f).read_text().splitlines())
    return [ln for ln in stripped if ln]

  host = {norm(ln.split("==")[0]) for ln in lines("host_packages.txt")}
  carried = [norm(ln.split("==")[0]) for ln in lines("kit_requirements.txt")]
  assert len(carried) == len(set(carried)) and not set(carried) & host
  assert {"mjlab", "mujoco", "mujoco-warp", "warp-lang", "rsl-rl-lib", "tyro"} <= set(carried)
  assert "torch" not in carried
  pins = {norm(ln.split("==")[0]): ln.split("==")[1] for ln in (REPO / "requirements.txt").read_text().split()
          if "==" in ln}
  versions = dict(ln.split("==") for ln in lines("kit_requirements.txt"))
  for name in ("mjlab", "mujoco", "mujoco-warp", "rsl-rl-lib", "tyro"):
    assert versions[name] == pins[name], name
  for rule in kit.read_prune_rules(OFFLINE / "prune.txt"):
    assert rule["dist"] in carried


# ------------------------------------------------------------------------------------- slow: pruning


def _pruned_paths() -> list[tuple[str, str]]:
  """(absolute glob, rule) of each prune rule, in this environment's site-packages."""
  from importlib import metadata

  out = []
  for r in kit.read_prune_rules(OFFLINE / "prune.txt"):
    d = metadata.distribution(r["dist"])
    out.append((str(Path(d.locate_file(r["glob"]))), f"{r['action']} {r['dist']} {r['glob']}"))
  return out


_AUDIT = r"""
import fnmatch, json, os, sys
globs = json.loads(os.environ["PRUNED_GLOBS"])
hits = []
def hook(event, args):
  if event in ("open", "ctypes.dlopen", "os.exec", "os.posix_spawn", "subprocess.Popen", "os.system"):
    for a in args:
      for s in (a if isinstance(a, (list, tuple)) else (a,)):
        if isinstance(s, (str, bytes, os.PathLike)):
          s = os.path.abspath(os.fsdecode(s))
          if any(fnmatch.fnmatch(s, g) for g in globs):
            argv = [os.fsdecode(x) for x in args[1]] if event == "subprocess.Popen" and args[1] else None
            hits.append((event, s, argv))
sys.addaudithook(hook)
"""
"""Records in ``hits`` every open, dlopen, exec and process start that names a pruned file."""


def _audited(body: str, *args, timeout=60):
  env = {**os.environ, "PRUNED_GLOBS": json.dumps([g for g, _ in _pruned_paths()])}
  code = _AUDIT + body + "\nprint('HITS', json.dumps(hits))\n"
  r = subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True, cwd=REPO,
                     env=env, timeout=timeout)
  assert r.returncode == 0, r.stderr[-3000:]
  return json.loads(next(ln for ln in r.stdout.splitlines() if ln.startswith("HITS "))[5:])


def test_the_audit_hook_sees_a_pruned_file_being_opened():
  """The check below can fail: opening a pruned file is an event it records."""
  glob = Path(_pruned_paths()[0][0])
  target = next(p for p in glob.parent.glob(glob.name) if p.is_file())
  hits = _audited("open(sys.argv[1], 'rb').close()", target)
  assert hits == [["open", str(target), None]]


@pytest.mark.slow
def test_training_never_touches_pruned_files(tmp_path):
  """`loco train` (1 iteration), `loco export`, `loco eval` and `bench loco`, run with an audit hook on every
  open, dlopen, exec and process start: none names a file that prune.txt leaves out of the kit."""
  body = r"""
from omnistair.tasks import tools
from omnistair.tasks.evaluation import evaluate
out = sys.argv[1]
s = tools.train("Omnistair-Stairs-Unitree-G1", 4, 1, None, out + "/run", device="cpu", num_steps_per_env=4)
tools.export(s["checkpoint"], "Omnistair-Stairs-Unitree-G1", out + "/policy.onnx")
evaluate("Omnistair-Stairs-Unitree-G1", s["checkpoint"], (0.05, 0.14), 0.3, 0.6, 1, out + "/eval", "cpu", True, 0.2)
tools.bench("Omnistair-Stairs-Unitree-G1", "Mjlab-Velocity-Rough-Unitree-G1", 2, 2, 1, "cpu", chunk=2)
"""
  stubs = [g for g, rule in _pruned_paths() if rule.startswith("stub ")]
  probe = lambda h: (h[0] == "subprocess.Popen" and any(fnmatch.fnmatch(h[1], g) for g in stubs)
                     and len(h[2]) == 2 and h[2][1] == "-version")  # a stub's -version probe
  hits = _audited(body, tmp_path, timeout=1500)
  assert [h for h in hits if not probe(h)] == []
  assert (tmp_path / "eval" / "loco_eval.json").is_file() and (tmp_path / "policy.onnx").is_file()
