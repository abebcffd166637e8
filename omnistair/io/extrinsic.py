"""Where the lidar sits on the robot: the base-to-sensor extrinsic of a recording, from flags or a YAML file.

A cloud in the sensor frame is put in the odometry frame with ``odom_T_base(t) @ base_T_sensor``; the
odometry's child frame is the base (the G1's pelvis). The YAML file (all keys but ``xyz`` optional)::

  parent: torso_link        # 'pelvis' (the odometry's child frame; default) or a G1 body of the
                            # waist and torso (:data:`G1_BODIES_IN_PELVIS`: then composed with its
                            # pose in the pelvis, waist joints at zero)
  xyz: [0.0002835, 0.00003, 0.428434]   # sensor origin in the parent frame (m)
  rpy: [3.1415926, 0.0511, 0.0]         # URDF roll, pitch, yaw (rad); or quat_wxyz: [w, x, y, z]
  frame_id: [livox_frame, mid360_link]  # the clouds' header.frame_id this is for (a warning otherwise)

which is a URDF joint's ``<origin xyz=... rpy=...>`` with its ``<parent link=...>``. See
docs/recordings.md for the G1's two ``mid360_joint`` variants and how to read yours off the robot.

The default (:func:`g1_mid360`) is omnistair's G1 mount, kept here as numbers (:data:`G1_MID360_JOINT` on
``torso_link``, and the G1's ``torso_link`` in the pelvis): the robot needs no model file, nor MuJoCo, to
place its lidar. tests/io/test_extrinsic.py checks them against the simulated scene
(:class:`omnistair.sim.scene.Mid360Mount` on mjlab's G1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from omnistair.errors import InputFileError, UsageError
from omnistair.perception.frames import quat_to_mat, rpy_to_quat

G1_MID360_FRAME_IDS = ("mid360", "livox_frame", "mid360_link")
"""Frame ids a G1 Mid-360 cloud carries: ``omnistair record``'s, the Livox driver's default, Unitree's URDF link."""
G1_MID360_SOURCE = "G1 Mid-360 (omnistair's mid360_joint)"


@dataclass(frozen=True)
class UrdfOrigin:
  """A URDF joint's ``<origin xyz=... rpy=...>`` on its ``<parent link=...>``."""

  parent: str
  xyz: tuple[float, float, float]  # m, in the parent frame
  rpy: tuple[float, float, float]  # rad, URDF roll, pitch, yaw


G1_MID360_JOINT = UrdfOrigin("torso_link", (0.0002835, 0.00003, 0.428434), (math.pi, 0.0511, 0.0))
"""omnistair's G1 Mid-360 mount: Unitree's G1 URDF ``mid360_joint``, the sensor upside down in the head, pitched
2.9 degrees (the other variant, upright, is in docs/recordings.md)."""
G1_BODIES_IN_PELVIS: dict[str, tuple[float, float, float]] = {
  "pelvis": (0.0, 0.0, 0.0),
  "waist_yaw_link": (0.0, 0.0, 0.0),
  "waist_roll_link": (-0.0039635, 0.0, 0.044),
  "torso_link": (-0.0039635, 0.0, 0.044),
}
"""Origin (m) of each G1 body of the waist and torso in the pelvis frame, waist joints at zero (their axes then
line up with the pelvis's: no rotation); from mjlab's ``g1.xml``, the chain pelvis -> waist_yaw_link ->
waist_roll_link -> torso_link."""


@dataclass(frozen=True)
class SensorExtrinsic:
  """The sensor pose in the base (pelvis) frame, and the cloud frame ids it is for."""

  xyz: np.ndarray  # [3] m
  rot: np.ndarray  # [3, 3], sensor axes in the base frame
  frame_ids: tuple[str, ...] = ()
  source: str = G1_MID360_SOURCE

  def as_tuple(self) -> tuple[np.ndarray, np.ndarray]:
    return self.xyz, self.rot


def g1_mid360() -> SensorExtrinsic:
  """omnistair's G1 Mid-360 mount in the pelvis frame (:data:`G1_MID360_JOINT` on torso_link, waist joints at
  zero), for the frame ids :data:`G1_MID360_FRAME_IDS`."""
  m = G1_MID360_JOINT
  return make_extrinsic(m.xyz, m.rpy, parent=m.parent, frame_ids=G1_MID360_FRAME_IDS,
                        source=G1_MID360_SOURCE)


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
  if parent not in G1_BODIES_IN_PELVIS:
    raise InputFileError(f"{where}: parent {parent!r} is neither 'pelvis' nor a body of the G1's waist and torso "
                         f"({', '.join(b for b in G1_BODIES_IN_PELVIS if b != 'pelvis')})")
  p = np.asarray(G1_BODIES_IN_PELVIS[parent]) + p  # the body's axes are the pelvis's: no rotation to compose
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
