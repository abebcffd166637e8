"""The recording of a closed-loop run, for seeing it afterwards: per control tick the robot's pose and the map the
policy saw, and the footholds with their hazard; one ``.npz`` file.

Per tick (:meth:`RunRecording.add_tick`, every 20 ms): the time, MuJoCo's ``qpos`` (a copy), the supervisor's
mode, the policy map (28 x 20 heights in the foot frame, :data:`omnistair.grid.GRID`; which cells were
measured when the map came from the rolling map), the foot frame the controller extracted it for (odometry
frame, as :class:`~omnistair.perception.frames.FootFrame` ``x, y, z, yaw``) and the true foot frame (the
simulator's pelvis pose, the lowest sole's height): the views draw the map at the true one, so that what
the robot believed lies over what is there. Ticks without a map (before the first cloud, damping) hold NaN.

Footholds (:meth:`RunRecording.add_foothold`): the sole site at a touchdown, its heading and its hazard by
``deploy eval``'s rule (:mod:`omnistair.sim.footsteps`): ``safe``, ``edge`` (edge landing), ``riser`` (riser
collision during the swing or at the touchdown) or ``edge+riser``.

:class:`RunRecorder` is an observer for :meth:`omnistair.sim.closed_loop.ClosedLoopSim.run` that fills a
recording tick by tick (footholds counted while the policy walks)::

  recording = RunRecording(terrain=terrain)
  run = sim.run(RunRecorder(recording))
  recording.save("run.npz")

The file (``np.savez_compressed``, read without pickle) also holds the terrain spec (so :meth:`scene_model`
rebuilds a MuJoCo scene to view it with), the joint names and free-form metadata (JSON).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from omnistair import strict_json
from omnistair.errors import InputFileError, UserError
from omnistair.grid import GRID
from omnistair.terrain.spec import TerrainSpec

FORMAT = "omnistair.run_recording/1"
HAZARDS = ("safe", "edge", "riser", "edge+riser")
"""Foothold labels; the code stored per foothold is the index (edge: 1, riser: 2, both: 3)."""
HAZARD_RGB = {"safe": (40, 180, 60), "edge": (255, 150, 0), "riser": (220, 30, 30), "edge+riser": (200, 0, 160)}
"""Foothold colours of the views (0-255)."""
FEET = ("left", "right")


def hazard_label(edge: bool, riser: bool) -> str:
  """The label of a touchdown from the two hazards of :class:`~omnistair.sim.footsteps.FootstepCounter`."""
  return HAZARDS[int(bool(edge)) + 2 * int(bool(riser))]


def height_rgb(h: np.ndarray, lo: float = -0.3, hi: float = 0.3) -> np.ndarray:
  """Colours (uint8 [..., 3]) of heights (m): blue below ``lo``, through green and yellow, to red above ``hi``;
  NaN grey."""
  stops = np.array([[40, 60, 200], [30, 170, 200], [60, 190, 80], [240, 220, 40], [220, 50, 40]], np.float64)
  h = np.asarray(h, np.float64)
  u = np.clip((np.nan_to_num(h, nan=lo) - lo) / (hi - lo), 0.0, 1.0) * (len(stops) - 1)
  k = np.minimum(u.astype(int), len(stops) - 2)
  w = (u - k)[..., None]
  rgb = stops[k] * (1 - w) + stops[k + 1] * w
  rgb[np.isnan(h)] = 128
  return rgb.astype(np.uint8)


def _frame_row(frame) -> np.ndarray:
  """[x, y, z, yaw] of a FootFrame (or a sequence of 4); NaN for None."""
  if frame is None:
    return np.full(4, np.nan)
  if hasattr(frame, "yaw"):
    return np.array([frame.x, frame.y, frame.z, frame.yaw], np.float64)
  row = np.asarray(frame, np.float64).reshape(-1)
  if row.shape != (4,):
    raise ValueError(f"a foot frame is (x, y, z, yaw), got shape {row.shape}")
  return row


@dataclass
class RunRecording:
  """Ticks and footholds of one run (lists while recording; :meth:`save` stacks them)."""

  terrain: TerrainSpec | None = None
  """The run's TerrainSpec (saved as its dict; lets :meth:`scene_model` rebuild the scene)."""
  joint_names: tuple[str, ...] = ()
  meta: dict = field(default_factory=dict)
  """Free-form JSON-able facts of the run (policy, map mode, seed...; :mod:`omnistair.strict_json`: NaN as null)."""
  t: list[float] = field(default_factory=list)
  qpos: list[np.ndarray] = field(default_factory=list)
  mode: list[str] = field(default_factory=list)
  map_height: list[np.ndarray] = field(default_factory=list)
  map_measured: list[np.ndarray] = field(default_factory=list)
  map_frame: list[np.ndarray] = field(default_factory=list)
  true_frame: list[np.ndarray] = field(default_factory=list)
  footholds: list[tuple[float, int, np.ndarray, float, int]] = field(default_factory=list)
  """(t, foot index, sole site position [3], heading, hazard code) per touchdown."""

  def __len__(self) -> int:
    return len(self.t)

  def add_tick(self, t: float, qpos: np.ndarray, policy_map=None, frame=None, true_frame=None,
               mode: str = "") -> None:
    """One control tick. ``policy_map``: a :class:`~omnistair.deploy.perception.PolicyMap`, a [28, 20] array or
    None; ``frame``: the controller's FootFrame (or None); ``true_frame``: the true one (None: ``frame``)."""
    qpos = np.array(qpos, np.float64, copy=True).reshape(-1)
    if self.qpos and qpos.shape != self.qpos[0].shape:
      raise ValueError(f"qpos has {qpos.size} entries, the recording's earlier ticks {self.qpos[0].size}")
    height = getattr(policy_map, "height", policy_map)
    measured = np.ones(GRID.shape, bool)
    if height is None:
      height = np.full(GRID.shape, np.nan, np.float32)
    else:
      height = np.array(height, np.float32, copy=True)
      if height.shape != GRID.shape:
        raise ValueError(f"a policy map is {GRID.shape}, got {height.shape}")
      local = getattr(policy_map, "local", None)
      if local is not None:
        measured = ~np.asarray(local.invalid, bool)
    self.t.append(float(t))
    self.qpos.append(qpos)
    self.mode.append(str(mode))
    self.map_height.append(height)
    self.map_measured.append(measured)
    self.map_frame.append(_frame_row(frame))
    self.true_frame.append(_frame_row(true_frame if true_frame is not None else frame))

  def add_foothold(self, t: float, foot: int | str, pos: np.ndarray, yaw: float = 0.0, hazard: str = "safe") -> None:
    """One touchdown: the foot (0/'left', 1/'right'), the sole site's world position, its heading and label."""
    f = FEET.index(foot) if isinstance(foot, str) else int(foot)
    if hazard not in HAZARDS:
      raise ValueError(f"hazard must be one of {HAZARDS}, got {hazard!r}")
    self.footholds.append((float(t), f, np.asarray(pos, np.float64).reshape(3).copy(), float(yaw),
                           HAZARDS.index(hazard)))

  # ------------------------------------------------------------------------------------------ arrays
  def arrays(self) -> dict[str, np.ndarray]:
    """The stacked arrays (what :meth:`save` writes, less the metadata)."""
    n, nq = len(self.t), (self.qpos[0].size if self.qpos else 0)
    fh = self.footholds
    return {
      "t": np.asarray(self.t, np.float64), "qpos": np.asarray(self.qpos, np.float64).reshape(n, nq),
      "mode": np.asarray(self.mode, dtype=str).reshape(n),
      "map_height": np.asarray(self.map_height, np.float32).reshape((n, *GRID.shape)),
      "map_measured": np.asarray(self.map_measured, bool).reshape((n, *GRID.shape)),
      "map_frame": np.asarray(self.map_frame, np.float64).reshape(n, 4),
      "true_frame": np.asarray(self.true_frame, np.float64).reshape(n, 4),
      "foothold_t": np.array([f[0] for f in fh], np.float64),
      "foothold_foot": np.array([f[1] for f in fh], np.int8),
      "foothold_pos": np.array([f[2] for f in fh], np.float64).reshape(len(fh), 3),
      "foothold_yaw": np.array([f[3] for f in fh], np.float64),
      "foothold_hazard": np.array([f[4] for f in fh], np.int8),
    }

  def tick_at(self, t: float) -> int:
    """Index of the last tick at or before ``t`` (the first one before it)."""
    return max(0, int(np.searchsorted(np.asarray(self.t), t + 1e-9, side="right")) - 1)

  def map_points(self, i: int) -> np.ndarray | None:
    """World points [560, 3] of tick ``i``'s policy map at its true foot frame (cell centres at their heights;
    None when the tick had no map)."""
    h, fr = self.map_height[i], self.true_frame[i]
    if np.isnan(fr).any() or np.isnan(h).all():
      return None
    x, y, z, yaw = fr
    c, s = np.cos(yaw), np.sin(yaw)
    cxy = GRID.centers_xy().reshape(-1, 2)
    wx = x + c * cxy[:, 0] - s * cxy[:, 1]
    wy = y + s * cxy[:, 0] + c * cxy[:, 1]
    return np.stack([wx, wy, z + h.reshape(-1).astype(np.float64)], axis=-1)

  def footholds_until(self, t: float) -> tuple[np.ndarray, np.ndarray]:
    """(positions [F, 3], hazard codes [F]) of the touchdowns at or before ``t``."""
    sel = [f for f in self.footholds if f[0] <= t + 1e-9]
    return (np.array([f[2] for f in sel], np.float64).reshape(len(sel), 3),
            np.array([f[4] for f in sel], np.int8))

  # -------------------------------------------------------------------------------------------- file
  def save(self, path: str | Path) -> Path:
    """Write the recording to one ``.npz`` (the suffix is added when missing); returns the path written."""
    from omnistair.terrain.spec_file import terrain_to_dict

    path = Path(path)
    if path.suffix != ".npz":
      path = path.with_name(path.name + ".npz")
    meta = {"format": FORMAT, "joint_names": list(self.joint_names), "meta": self.meta,
            "terrain": None if self.terrain is None else terrain_to_dict(self.terrain)}
    try:
      path.parent.mkdir(parents=True, exist_ok=True)
      np.savez_compressed(path, meta=np.array(strict_json.dumps(meta)), **self.arrays())
    except OSError as e:
      raise UserError(f"cannot write the run recording {path}: {e.strerror or e}; give a writable path") from None
    return path

  @staticmethod
  def load(path: str | Path) -> "RunRecording":
    """Read a file of :meth:`save`; a missing or malformed file is an InputFileError."""
    from omnistair.terrain.spec_file import parse_terrain

    path = Path(path)
    if not path.is_file():
      raise InputFileError(f"{path}: no such run recording (write one with RunRecording.save)")
    try:
      with np.load(path, allow_pickle=False) as z:
        meta = json.loads(str(z["meta"]))
        if meta.get("format") != FORMAT:
          raise ValueError(f"format {meta.get('format')!r}, expected {FORMAT!r}")
        a = {k: z[k] for k in z.files if k != "meta"}
      terrain = None if meta["terrain"] is None else parse_terrain(meta["terrain"], meta["terrain"].get("name", ""))
    except (OSError, ValueError, KeyError) as e:
      raise InputFileError(f"{path}: not a run recording ({e})") from None
    rec = RunRecording(terrain=terrain, joint_names=tuple(meta["joint_names"]), meta=meta["meta"])
    rec.t = a["t"].tolist()
    rec.qpos = list(a["qpos"])
    rec.mode = [str(m) for m in a["mode"]]
    rec.map_height, rec.map_measured = list(a["map_height"]), list(a["map_measured"])
    rec.map_frame, rec.true_frame = list(a["map_frame"]), list(a["true_frame"])
    rec.footholds = [(float(t), int(f), p, float(y), int(h)) for t, f, p, y, h in zip(
      a["foothold_t"], a["foothold_foot"], a["foothold_pos"], a["foothold_yaw"], a["foothold_hazard"])]
    return rec

  def scene_model(self):
    """A MuJoCo scene to view the recording with (:func:`omnistair.sim.scene.build_scene` of its terrain; the
    qpos layout is that of the physics model)."""
    from omnistair.sim.scene import build_scene

    if self.terrain is None:
      raise UserError("the run recording holds no terrain: pass the MuJoCo model of the run to the view")
    return build_scene(self.terrain)


def check_model(model, recording: RunRecording) -> None:
  """UserError when ``recording``'s qpos does not fit ``model`` (another robot or scene)."""
  if not len(recording):
    raise UserError("the run recording has no ticks: record a run (RunRecorder) before viewing it")
  nq = recording.qpos[0].size
  if nq != model.nq:
    raise UserError(f"the run recording's qpos has {nq} entries, the model {model.nq}: view it with the run's model")


class RunRecorder:
  """Observer of :meth:`ClosedLoopSim.run` (``observer(rec, sim)``, after each tick) that fills ``recording``:
  the tick (``sim.robot.data.qpos``, the tick record's map and frame, the true foot frame) and the footholds
  (:class:`~omnistair.sim.footsteps.FootstepCounter` on ``sim.model`` / ``sim.terrain``, counted while the
  supervisor is in a walking mode)."""

  def __init__(self, recording: RunRecording, footholds: bool = True):
    self.recording = recording
    self.footholds = footholds
    self._counter = None
    self._sites: list[int] = []

  def __call__(self, rec, sim) -> None:
    from omnistair.deploy.supervisor import WALKING
    from omnistair.perception.frames import FootFrame

    robot, r = sim.robot, self.recording
    if not r.joint_names:
      r.joint_names = tuple(robot.joint_names)
    if r.terrain is None:
      r.terrain = sim.terrain
    pos, quat = robot.base_pose()
    true = FootFrame.from_base(pos, quat, support_z=float(robot.sole_positions()[:, 2].min()))
    r.add_tick(rec.t, robot.data.qpos, rec.policy_map, rec.frame, true, rec.mode)
    if self.footholds:
      self._touchdowns(rec.t, sim, rec.mode in WALKING)

  def _touchdowns(self, t: float, sim, counting: bool) -> None:
    from omnistair.sim.footsteps import FOOT_SITES, FootstepCounter

    if self._counter is None:
      self._counter = FootstepCounter(sim.model, sim.terrain)
      self._sites = [sim.model.site(s).id for s in FOOT_SITES]
    c = self._counter
    steps, edge, riser = c.steps.copy(), c.edge.copy(), c.riser.copy()
    c.update(sim.robot.data, counting)
    for f in np.flatnonzero(c.steps > steps):
      sid = self._sites[f]
      mat = sim.robot.data.site_xmat[sid].reshape(3, 3)
      self.recording.add_foothold(t, int(f), sim.robot.data.site_xpos[sid], float(np.arctan2(mat[1, 0], mat[0, 0])),
                                  hazard_label(c.edge[f] > edge[f], c.riser[f] > riser[f]))
