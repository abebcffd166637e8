"""Where the lidar sits on the robot: the base-to-sensor extrinsic of a recording, from flags or a YAML file.

A cloud in the sensor frame is put in the odometry frame with ``odom_T_base(t) @ base_T_sensor``; the
odometry's child frame is the base (the G1's pelvis). The YAML file (all keys but ``xyz`` optional)::

  parent: torso_link        # 'pelvis' (the odometry's child frame; default) or a G1 body such as
                            # 'torso_link' (then composed with the G1's pelvis-to-torso_link in its
                            # default pose, waist joints at zero)
  xyz: [0.0002835, 0.00003, 0.428434]   # sensor origin in the parent frame (m)
  rpy: [3.1415926, 0.0511, 0.0]         # URDF roll, pitch, yaw (rad); or quat_wxyz: [w, x, y, z]
  frame_id: [livox_frame, mid360_link]  # the clouds' header.frame_id this is for (a warning otherwise)

which is a URDF joint's ``<origin xyz=... rpy=...>`` with its ``<parent link=...>``. See
docs/recordings.md for the G1's two ``mid360_joint`` variants and how to read yours off the robot.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from omnistair.errors import InputFileError, UsageError
from omnistair.perception.frames import quat_to_mat, rpy_to_quat

G1_MID360_FRAME_IDS = ("mid360", "livox_frame", "mid360_link")
"""Frame ids a G1 Mid-360 cloud carries: ``omnistair record``'s, the Livox driver's default, Unitree's URDF link."""


@dataclass(frozen=True)
class SensorExtrinsic:
  """The sensor pose in the base (pelvis) frame, and the cloud frame ids it is for."""

  xyz: np.ndarray  # [3] m
  rot: np.ndarray  # [3, 3], sensor axes in the base frame
  frame_ids: tuple[str, ...] = ()
  source: str = "G1 Mid-360 (omnistair's mid360_joint)"

  def as_tuple(self) -> tuple[np.ndarray, np.ndarray]:
    return self.xyz, self.rot


def g1_mid360() -> SensorExtrinsic:
  """omnistair's G1 Mid-360 mount (:class:`omnistair.sim.scene.Mid360Mount` on torso_link, in the pelvis)."""
  from omnistair.replay import g1_mid360_extrinsic

  xyz, rot = g1_mid360_extrinsic()
  return SensorExtrinsic(xyz, rot, G1_MID360_FRAME_IDS)


def _vector(v, n: int, key: str, where: str) -> np.ndarray:
  try:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
  except (TypeError, ValueError):
    a = np.zeros(0)
  if a.shape != (n,) or not np.all(np.isfinite(a)):
    raise InputFileError(f"{where}: {key} must be {n} finite numbers, got {v!r}")
  return a


def make_extrinsic(xyz, rpy=None, quat_wxyz=None, parent: str = "pelvis", frame_ids=(), where: str = "extrinsic",
                   source: str | None = None) -> SensorExtrinsic:
  """The extrinsic of a URDF-style origin (``xyz``, ``rpy`` or ``quat_wxyz``) on ``parent``."""
  p = _vector(xyz, 3, "xyz", where)
  if quat_wxyz is not None:
    q = _vector(quat_wxyz, 4, "quat_wxyz", where)
    if np.linalg.norm(q) < 1e-6:
      raise InputFileError(f"{where}: quat_wxyz has zero norm")
  else:
    q = rpy_to_quat(*_vector([0.0, 0.0, 0.0] if rpy is None else rpy, 3, "rpy", where))
  rot = quat_to_mat(q)
  if parent != "pelvis":
    from omnistair.replay import g1_body_in_pelvis

    try:
      bp, br = g1_body_in_pelvis(parent)
    except KeyError as e:
      raise InputFileError(f"{where}: parent {parent!r} is neither 'pelvis' nor a body of the G1 model") from e
    p, rot = bp + br @ p, br @ rot
  ids = (frame_ids,) if isinstance(frame_ids, str) else tuple(str(f) for f in frame_ids)
  return SensorExtrinsic(p, rot, ids, source or f"{where} (on {parent})")


def load_extrinsic(path: str | Path) -> SensorExtrinsic:
  """The extrinsic of a YAML file (format in this module's docstring); errors name the file."""
  import yaml

  path = Path(path)
  try:
    doc = yaml.safe_load(path.read_text())
  except yaml.YAMLError as e:
    raise InputFileError(f"{path}: malformed YAML ({type(e).__name__})") from e
  except UnicodeDecodeError as e:
    raise InputFileError(f"{path}: not a text file") from e
  if not isinstance(doc, dict) or "xyz" not in doc:
    raise InputFileError(f"{path}: an extrinsic file needs at least 'xyz' (and 'rpy' or 'quat_wxyz')")
  unknown = set(doc) - {"parent", "xyz", "rpy", "quat_wxyz", "frame_id"}
  if unknown:
    raise InputFileError(f"{path}: unknown keys {sorted(unknown)} (known: parent, xyz, rpy, quat_wxyz, frame_id)")
  if "rpy" in doc and "quat_wxyz" in doc:
    raise InputFileError(f"{path}: give 'rpy' or 'quat_wxyz', not both")
  return make_extrinsic(doc["xyz"], doc.get("rpy"), doc.get("quat_wxyz"), str(doc.get("parent", "pelvis")),
                        doc.get("frame_id", ()), where=str(path), source=str(path))


def resolve_extrinsic(path: Path | None, xyz=None, rpy=None, parent: str = "pelvis") -> SensorExtrinsic:
  """The extrinsic a command uses: a YAML file, or ``xyz`` / ``rpy`` flags, or omnistair's G1 Mid-360."""
  if path is not None and (xyz is not None or rpy is not None):
    raise UsageError("--extrinsic FILE and --sensor-xyz / --sensor-rpy exclude each other")
  if path is not None:
    return load_extrinsic(path)
  if xyz is not None or rpy is not None:
    if xyz is None:
      raise UsageError("--sensor-rpy needs --sensor-xyz")
    try:
      return make_extrinsic(xyz, rpy, parent=parent, where="--sensor-xyz/--sensor-rpy")
    except InputFileError as e:
      raise UsageError(str(e)) from e
  return g1_mid360()
