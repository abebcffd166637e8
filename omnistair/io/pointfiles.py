"""Point files users have (.npy, .pcd, .ply) and trajectories (TUM text), read into numpy; for ``omnistair convert``.

Every reader returns float32 [N, 3] x, y, z (other fields are not read) and raises
:class:`~omnistair.errors.InputFileError` naming the file and what is wrong with it:

* ``.npy``: an [N, >=3] numeric array (x, y, z first) or a structured array with fields x, y, z;
* ``.pcd`` (PCL): DATA ascii, binary or binary_compressed (LZF), fields x, y, z of any TYPE/SIZE;
* ``.ply``: format ascii, binary_little_endian or binary_big_endian; the vertex element's x, y, z
  (elements before it may not have list properties in a binary file).

Trajectories: :func:`read_tum` reads the TUM RGB-D format, one pose per line
``t x y z qx qy qz qw`` (s, m, unit quaternion with w last), ``#`` comments, space or comma separated.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from omnistair.errors import InputFileError

POINT_SUFFIXES = (".npy", ".pcd", ".ply")

_PCD_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4", ("I", 8): "i8",
              ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4", ("U", 8): "u8"}
_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
              "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
              "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}


def natural_key(path: Path) -> list:
  """Sort key that orders frame_2 before frame_10."""
  return [int(s) if s.isdigit() else s for s in re.split(r"(\d+)", path.name)]


def point_files(paths) -> list[Path]:
  """The point files of ``paths`` (files, and folders' .npy / .pcd / .ply files in natural order)."""
  out: list[Path] = []
  for p in map(Path, paths):
    if p.is_dir():
      found = sorted((f for f in p.iterdir() if f.suffix.lower() in POINT_SUFFIXES), key=natural_key)
      if not found:
        raise InputFileError(f"{p}: a folder without .npy, .pcd or .ply files")
      out += found
    elif not p.exists():
      raise FileNotFoundError(2, "point file not found", str(p))
    elif p.suffix.lower() not in POINT_SUFFIXES:
      raise InputFileError(f"{p}: not a point file (.npy, .pcd or .ply)")
    else:
      out.append(p)
  return out


def _xyz(a: np.ndarray, path: Path) -> np.ndarray:
  pts = np.ascontiguousarray(a, dtype=np.float32)
  if pts.ndim != 2 or pts.shape[1] != 3:
    raise InputFileError(f"{path}: points must be [N, 3], got {list(pts.shape)}")
  return pts


def read_npy(path: Path) -> np.ndarray:
  try:
    a = np.load(path, allow_pickle=False)
  except (ValueError, OSError, EOFError) as e:
    raise InputFileError(f"{path}: not a readable .npy file ({type(e).__name__}: {e})") from e
  if a.dtype.names:
    if not {"x", "y", "z"} <= set(a.dtype.names):
      raise InputFileError(f"{path}: structured array without fields x, y, z (fields {list(a.dtype.names)})")
    return _xyz(np.column_stack([a["x"].ravel(), a["y"].ravel(), a["z"].ravel()]), path)
  if a.ndim != 2 or a.shape[1] < 3 or not np.issubdtype(a.dtype, np.number):
    raise InputFileError(f"{path}: an .npy of points must be a numeric [N, >=3] array, got {a.dtype} "
                         f"{list(a.shape)}")
  return _xyz(a[:, :3], path)


def lzf_decompress(data: bytes, size: int) -> bytes:
  """LZF (liblzf) decompression, as PCL's binary_compressed writes it; ValueError on corrupt input."""
  out = bytearray(size)
  i = o = 0
  n = len(data)
  while i < n:
    ctrl = data[i]
    i += 1
    if ctrl < 32:  # a literal run of ctrl + 1 bytes
      k = ctrl + 1
      if i + k > n or o + k > size:
        raise ValueError("LZF literal runs past the data")
      out[o:o + k] = data[i:i + k]
      i += k
      o += k
      continue
    length = ctrl >> 5
    if length == 7:
      if i >= n:
        raise ValueError("LZF back reference cut short")
      length += data[i]
      i += 1
    if i >= n:
      raise ValueError("LZF back reference cut short")
    ref = o - ((ctrl & 0x1F) << 8) - data[i] - 1
    i += 1
    length += 2
    if ref < 0 or o + length > size:
      raise ValueError("LZF back reference outside the data")
    for _ in range(length):  # may overlap what it writes
      out[o] = out[ref]
      o += 1
      ref += 1
  if o != size:
    raise ValueError(f"LZF gave {o} bytes, the header says {size}")
  return bytes(out)


def read_pcd(path: Path) -> np.ndarray:
  raw = path.read_bytes()
  header: dict[str, list[str]] = {}
  pos = 0
  while True:
    end = raw.find(b"\n", pos)
    if end < 0:
      raise InputFileError(f"{path}: PCD header without a DATA line")
    line = raw[pos:end].decode(errors="replace").strip()
    pos = end + 1
    if not line or line.startswith("#"):
      continue
    key, *vals = line.split()
    header[key.upper()] = vals
    if key.upper() == "DATA":
      break
  try:
    fields = header["FIELDS"]
    sizes = [int(s) for s in header["SIZE"]]
    types = header["TYPE"]
    counts = [int(c) for c in header.get("COUNT", ["1"] * len(fields))]
    n = int(header["POINTS"][0]) if "POINTS" in header else int(header["WIDTH"][0]) * int(header["HEIGHT"][0])
    mode = header["DATA"][0].lower()
  except (KeyError, IndexError, ValueError) as e:
    raise InputFileError(f"{path}: malformed PCD header ({type(e).__name__}: {e})") from e
  if not (len(fields) == len(sizes) == len(types) == len(counts)) or not {"x", "y", "z"} <= set(fields):
    raise InputFileError(f"{path}: PCD fields {fields} need x, y, z with a SIZE, TYPE and COUNT each")
  try:
    dts = [np.dtype(_PCD_TYPES[(t.upper(), s)]) for t, s in zip(types, sizes)]
  except KeyError as e:
    raise InputFileError(f"{path}: PCD TYPE/SIZE {e.args[0]} is not a number type") from e
  cols = {}
  try:
    if mode == "ascii":
      flat = [f"{f}_{j}" if c > 1 else f for f, c in zip(fields, counts) for j in range(c)]
      table = np.loadtxt(raw[pos:].decode().splitlines(), dtype=np.float64, ndmin=2)[:n]
      if table.shape[1] != len(flat):
        raise ValueError(f"{table.shape[1]} columns, the header gives {len(flat)}")
      cols = {k: table[:, flat.index(k)] for k in "xyz"}
    elif mode == "binary":
      dt = np.dtype({"names": fields, "formats": [(d, (c,)) if c > 1 else d for d, c in zip(dts, counts)]})
      rec = np.frombuffer(raw, dt, count=n, offset=pos)
      cols = {k: rec[k] for k in "xyz"}
    elif mode == "binary_compressed":
      import struct

      csize, usize = struct.unpack_from("<II", raw, pos)
      data = lzf_decompress(raw[pos + 8:pos + 8 + csize], usize)
      off = 0
      for f, d, c in zip(fields, dts, counts):  # column-major: all of one field, then the next
        a = np.frombuffer(data, d, count=n * c, offset=off)
        if f in ("x", "y", "z"):
          cols[f] = a[::c]
        off += n * c * d.itemsize
    else:
      raise InputFileError(f"{path}: PCD DATA {mode!r} is not ascii, binary or binary_compressed")
  except (ValueError, IndexError) as e:
    raise InputFileError(f"{path}: PCD data does not match its header ({type(e).__name__}: {e})") from e
  return _xyz(np.column_stack([cols["x"], cols["y"], cols["z"]]), path)


def read_ply(path: Path) -> np.ndarray:
  raw = path.read_bytes()
  if not raw.startswith(b"ply"):
    raise InputFileError(f"{path}: not a PLY file (no 'ply' magic)")
  end = raw.find(b"end_header")
  if end < 0:
    raise InputFileError(f"{path}: PLY header without end_header")
  body = raw.find(b"\n", end) + 1
  fmt, elements = None, []  # [name, count, [(type, name) | ("list", ...)]]
  for line in raw[:end].decode(errors="replace").splitlines()[1:]:
    parts = line.split()
    if not parts or parts[0] in ("comment", "obj_info"):
      continue
    if parts[0] == "format":
      fmt = parts[1]
    elif parts[0] == "element":
      elements.append([parts[1], int(parts[2]), []])
    elif parts[0] == "property" and elements:
      elements[-1][2].append(("list",) if parts[1] == "list" else (parts[1], parts[2]))
  if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
    raise InputFileError(f"{path}: PLY format {fmt!r} is not ascii or binary")
  names = [e[0] for e in elements]
  if "vertex" not in names:
    raise InputFileError(f"{path}: PLY without a vertex element")
  k = names.index("vertex")
  _, n, props = elements[k]
  if any(p[0] == "list" for p in props) or not {"x", "y", "z"} <= {p[1] for p in props}:
    raise InputFileError(f"{path}: the PLY vertex element needs x, y, z and no list property")
  try:
    if fmt == "ascii":
      lines = raw[body:].decode().splitlines()
      skip = sum(e[1] for e in elements[:k])
      table = np.loadtxt(lines[skip:skip + n], dtype=np.float64, ndmin=2)
      idx = [p[1] for p in props]
      cols = [table[:, idx.index(c)] for c in "xyz"]
    else:
      order = "<" if fmt == "binary_little_endian" else ">"
      off = body
      for e in elements[:k]:
        if any(p[0] == "list" for p in e[2]):
          raise InputFileError(f"{path}: a binary PLY element with list properties before the vertices")
        off += e[1] * sum(np.dtype(_PLY_TYPES[p[0]]).itemsize for p in e[2])
      dt = np.dtype({"names": [p[1] for p in props], "formats": [order + _PLY_TYPES[p[0]] for p in props]})
      rec = np.frombuffer(raw, dt, count=n, offset=off)
      cols = [rec[c] for c in "xyz"]
  except KeyError as e:
    raise InputFileError(f"{path}: PLY property type {e.args[0]!r} unknown") from e
  except (ValueError, IndexError) as e:
    raise InputFileError(f"{path}: PLY data does not match its header ({type(e).__name__}: {e})") from e
  return _xyz(np.column_stack(cols), path)


def read_points(path: str | Path) -> np.ndarray:
  """x, y, z of a point file, float32 [N, 3]."""
  path = Path(path)
  suffix = path.suffix.lower()
  if suffix == ".npy":
    return read_npy(path)
  if suffix == ".pcd":
    return read_pcd(path)
  if suffix == ".ply":
    return read_ply(path)
  raise InputFileError(f"{path}: not a point file (.npy, .pcd or .ply)")


def read_tum(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
  """(t [M], position [M, 3], quaternion wxyz [M, 4]) of a TUM trajectory file, sorted by time."""
  path = Path(path)
  rows = []
  for i, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
    line = line.split("#", 1)[0].strip()
    if not line:
      continue
    vals = line.replace(",", " ").split()
    try:
      row = [float(v) for v in vals]
    except ValueError:
      raise InputFileError(f"{path}:{i}: not numbers: {line[:60]!r}") from None
    if len(row) != 8:
      raise InputFileError(f"{path}:{i}: a TUM pose is 8 numbers (t x y z qx qy qz qw), got {len(row)}")
    if not np.all(np.isfinite(row)) or np.linalg.norm(row[4:]) < 1e-6:
      raise InputFileError(f"{path}:{i}: non-finite values or a zero quaternion")
    rows.append(row)
  if not rows:
    raise InputFileError(f"{path}: no pose in the file")
  a = np.array(rows)
  a = a[np.argsort(a[:, 0], kind="stable")]
  q = a[:, [7, 4, 5, 6]]
  return a[:, 0], a[:, 1:4], q / np.linalg.norm(q, axis=1, keepdims=True)
