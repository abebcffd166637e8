"""MP4 video of a recorded run (:mod:`omnistair.sim.run_recording`): MuJoCo's offscreen renderer, a camera that
follows the pelvis, the policy map and the footholds drawn into the scene, frames encoded by OpenCV (``mp4v``).

The OpenGL backend is found once per process (:func:`gl_backend`): ``MUJOCO_GL`` when it is set, else EGL, then
OSMesa, each tried first in a child process (a failed EGL start-up would otherwise spoil the OSMesa one:
PyOpenGL keeps the first platform it loads). ``import mujoco`` picks its own context class from ``MUJOCO_GL`` at
import (GLFW, which needs a display, when unset), so the renderer here creates the found backend's context itself
and draws with ``mjr_render``. Without any, :func:`render_video` raises a one-line UserError that says what to
install.

Overlays: the map the policy saw at each frame's tick as flat tiles at its cells' heights (coloured by height,
:func:`~omnistair.sim.run_recording.height_rgb`; unmeasured cells grey), drawn at the true foot frame; the
footholds so far as spheres coloured by hazard (green safe, orange edge landing, red riser collision).
"""

from __future__ import annotations

import importlib
import itertools
import math
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import mujoco
import numpy as np

from omnistair.errors import UsageError, UserError
from omnistair.grid import GRID
from omnistair.sim.run_recording import HAZARD_RGB, HAZARDS, RunRecording, check_model, height_rgb

GL_HELP = ("install a headless OpenGL (apt-get install libegl1 libgl1-mesa-dri, or libosmesa6) "
           "and set MUJOCO_GL=egl or MUJOCO_GL=osmesa")
_CONTEXT_MODULES = {"egl": "mujoco.egl", "osmesa": "mujoco.osmesa", "glfw": "mujoco.glfw", "glx": "mujoco.glfw"}
_PROBE = """
import importlib, mujoco
ctx = importlib.import_module({module!r}).GLContext(16, 16)
ctx.make_current()
m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom size="1"/></worldbody></mujoco>')
mujoco.MjrContext(m, mujoco.mjtFontScale.mjFONTSCALE_100).free()
ctx.free()
print("gl ok")
"""
_backend: str | None = None
SKY_RGB = (190, 205, 220)


def _probe(backend: str) -> bool:
  env = dict(os.environ, MUJOCO_GL=backend)
  if backend in ("egl", "osmesa"):
    env["PYOPENGL_PLATFORM"] = backend
  try:
    p = subprocess.run([sys.executable, "-c", _PROBE.format(module=_CONTEXT_MODULES[backend])], env=env,
                       capture_output=True, text=True, timeout=120)
  except (OSError, subprocess.TimeoutExpired):
    return False
  return p.returncode == 0 and "gl ok" in p.stdout


def gl_backend() -> str:
  """The OpenGL backend offscreen rendering uses in this process ('egl', 'osmesa', or ``MUJOCO_GL``'s value when
  it is set); a UserError when none works."""
  global _backend
  if _backend is None:
    asked = os.environ.get("MUJOCO_GL", "").strip().lower()
    if asked and asked not in _CONTEXT_MODULES:
      raise UserError(f"MUJOCO_GL={asked} cannot render offscreen: set MUJOCO_GL=egl or MUJOCO_GL=osmesa")
    tried = [asked] if asked else ["egl", "osmesa"]
    for b in tried:
      if _probe(b):
        _backend = b
        break
    else:
      raise UserError(f"no OpenGL for offscreen rendering (tried MUJOCO_GL={' and '.join(tried)}): {GL_HELP}")
  return _backend


@dataclass(frozen=True)
class TrackingCamera:
  """A free camera looking at the pelvis (low-passed with time constant ``smoothing_s``), from ``distance`` m at
  ``azimuth`` / ``elevation`` degrees (MuJoCo's convention: azimuth 90 looks along +y, elevation < 0 from above)."""

  body: str = "pelvis"
  distance: float = 3.0
  azimuth: float = 60.0
  elevation: float = -20.0
  smoothing_s: float = 0.3
  lookat_offset: tuple[float, float, float] = (0.0, 0.0, -0.25)


@dataclass(frozen=True)
class VideoInfo:
  """What :func:`render_video` wrote."""

  path: Path
  frames: int
  fps: float
  width: int
  height: int
  seconds: float


class OffscreenRenderer:
  """MuJoCo's scene drawn into an offscreen buffer of ``width`` x ``height`` with the :func:`gl_backend` context
  (the model's offscreen buffer size is raised as needed); :meth:`close` frees the GL resources."""

  def __init__(self, model: mujoco.MjModel, width: int, height: int, max_geom: int = 2000):
    backend = gl_backend()
    try:
      ctx_cls = importlib.import_module(_CONTEXT_MODULES[backend]).GLContext
    except ImportError as e:  # PyOpenGL already loaded for another platform in this process
      raise UserError(f"cannot use MUJOCO_GL={backend} in this process ({e}): set MUJOCO_GL={backend} before "
                      "starting it") from None
    self.model, self.width, self.height = model, width, height
    self._gl = ctx_cls(width, height)
    self._gl.make_current()
    vis = model.vis.global_
    old = (vis.offwidth, vis.offheight)
    vis.offwidth, vis.offheight = max(old[0], width), max(old[1], height)
    try:
      self._con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
    finally:
      vis.offwidth, vis.offheight = old
    mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
    self.scene = mujoco.MjvScene(model, maxgeom=max_geom)
    self.option = mujoco.MjvOption()
    self._pert = mujoco.MjvPerturb()
    self._rect = mujoco.MjrRect(0, 0, width, height)
    self._rgb = np.empty((height, width, 3), np.uint8)
    self._depth = np.empty((height, width), np.float32)

  def update(self, data: mujoco.MjData, camera: mujoco.MjvCamera) -> mujoco.MjvScene:
    """The scene of ``data`` (kinematics computed) seen by ``camera``; add overlay geoms to it, then :meth:`read`."""
    mujoco.mjv_updateScene(self.model, data, self.option, self._pert, camera, mujoco.mjtCatBit.mjCAT_ALL, self.scene)
    return self.scene

  def read(self) -> np.ndarray:
    """Draw the scene; an RGB image [H, W, 3] uint8 (row 0 at the top), the background (nothing drawn: the
    model has no skybox) filled with :data:`SKY_RGB`."""
    self._gl.make_current()
    mujoco.mjr_render(self._rect, self.scene, self._con)
    mujoco.mjr_readPixels(self._rgb, self._depth, self._rect, self._con)
    rgb = np.flipud(self._rgb).copy()
    rgb[np.flipud(self._depth) >= 1.0] = SKY_RGB
    return rgb

  def close(self) -> None:
    """Free the GL resources (idempotent); the context goes now, not at interpreter exit (OSMesa's would then
    fail in its finaliser)."""
    if self._con is not None:
      self._gl.make_current()
      self._con.free()
      self._con = None
      self._gl.free()
      self._gl = None


def add_geom(scene: mujoco.MjvScene, kind: mujoco.mjtGeom, size, pos, mat: np.ndarray, rgba) -> None:
  """One decoration geom in ``scene`` (dropped when the scene is full)."""
  if scene.ngeom >= scene.maxgeom:
    return
  mujoco.mjv_initGeom(scene.geoms[scene.ngeom], kind, np.asarray(size, np.float64), np.asarray(pos, np.float64),
                      np.asarray(mat, np.float64).reshape(9), np.asarray(rgba, np.float32))
  scene.ngeom += 1


def draw_overlays(scene: mujoco.MjvScene, recording: RunRecording, i: int, map_alpha: float = 0.7) -> None:
  """The policy map of tick ``i`` (tiles) and the footholds up to its time (spheres) into ``scene``."""
  pts = recording.map_points(i)
  if pts is not None:
    yaw = float(recording.true_frame[i][3])
    c, s = math.cos(yaw), math.sin(yaw)
    mat = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], np.float64)
    h = recording.map_height[i].reshape(-1)
    rgb = height_rgb(np.where(recording.map_measured[i].reshape(-1), h, np.nan)) / 255.0
    half = 0.45 * GRID.resolution
    for p, col in zip(pts, rgb):
      add_geom(scene, mujoco.mjtGeom.mjGEOM_BOX, (half, half, 0.004), p + (0, 0, 0.006), mat, (*col, map_alpha))
  pos, codes = recording.footholds_until(recording.t[i])
  eye = np.eye(3)
  for p, code in zip(pos, codes):
    col = np.asarray(HAZARD_RGB[HAZARDS[code]]) / 255.0
    add_geom(scene, mujoco.mjtGeom.mjGEOM_SPHERE, (0.035, 0, 0), p + (0, 0, 0.015), eye, (*col, 1.0))


def frame_times(recording: RunRecording, fps: float) -> np.ndarray:
  """The video's frame times: every 1 / fps s from the first tick to the last."""
  t0, t1 = recording.t[0], recording.t[-1]
  return t0 + np.arange(int(math.floor((t1 - t0) * fps + 1e-9)) + 1) / fps


def _camera(model: mujoco.MjModel, camera: TrackingCamera | str) -> tuple[mujoco.MjvCamera, int | None]:
  cam = mujoco.MjvCamera()
  if isinstance(camera, str):
    cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    if cid < 0:
      names = [model.cam(k).name for k in range(model.ncam)]
      raise UsageError(f"camera {camera!r} is not in the model (its cameras: {names}); or use a TrackingCamera")
    cam.type, cam.fixedcamid = mujoco.mjtCamera.mjCAMERA_FIXED, cid
    return cam, None
  bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, camera.body)
  if bid < 0:
    raise UsageError(f"TrackingCamera.body {camera.body!r} is not a body of the model")
  cam.type = mujoco.mjtCamera.mjCAMERA_FREE
  cam.distance, cam.azimuth, cam.elevation = camera.distance, camera.azimuth, camera.elevation
  return cam, bid


def render_frames(model: mujoco.MjModel, recording: RunRecording, fps: float = 25.0, width: int = 640,
                  height: int = 480, camera: TrackingCamera | str = TrackingCamera(), overlays: bool = True,
                  robot: bool = True) -> Iterator[np.ndarray]:
  """RGB frames [H, W, 3] uint8 of the recording at ``fps`` (each frame the last tick at or before its time);
  ``robot`` False draws geom group 0 only (scene.py's ground and terrain: the robot left out)."""
  check_model(model, recording)
  data = mujoco.MjData(model)
  cam, track = _camera(model, camera)
  n_over = GRID.nx * GRID.ny + len(recording.footholds) if overlays else 0
  r = OffscreenRenderer(model, width, height, max_geom=2 * model.ngeom + n_over + 100)
  if not robot:
    r.option.geomgroup[:] = 0
    r.option.geomgroup[0] = 1  # the world's geoms (scene.py: terrain group 0; robot visuals in group 2)
  lookat = None
  prev_t = None
  try:
    for t in frame_times(recording, fps):
      i = recording.tick_at(float(t))
      data.qpos[:] = recording.qpos[i]
      mujoco.mj_kinematics(model, data)
      mujoco.mj_comPos(model, data)
      mujoco.mj_camlight(model, data)
      if track is not None:
        target = data.xpos[track] + np.asarray(camera.lookat_offset)
        if lookat is None or camera.smoothing_s <= 0:
          lookat = target.copy()
        else:
          a = 1.0 - math.exp(-(t - prev_t) / camera.smoothing_s)
          lookat += a * (target - lookat)
        cam.lookat[:] = lookat
      prev_t = t
      scene = r.update(data, cam)
      if overlays:
        draw_overlays(scene, recording, i)
      yield r.read()
  finally:
    r.close()


def _check_args(path: Path, fps: float, width: int, height: int) -> None:
  if path.suffix.lower() != ".mp4":
    raise UsageError(f"video path {path} must end in .mp4")
  if not (fps > 0 and math.isfinite(fps)):
    raise UsageError(f"fps must be positive, got {fps}")
  for name, v in (("width", width), ("height", height)):
    if int(v) != v or v < 16 or v % 2:
      raise UsageError(f"video {name} must be an even number of pixels >= 16, got {v}")


def render_video(model: mujoco.MjModel, recording: RunRecording, path: str | Path, fps: float = 25.0,
                 width: int = 640, height: int = 480, camera: TrackingCamera | str = TrackingCamera(),
                 overlays: bool = True) -> VideoInfo:
  """Render ``recording`` (qpos in ``model``'s layout) to an MP4 at ``path``; checks the file reads back."""
  import cv2

  path = Path(path)
  _check_args(path, fps, width, height)
  try:
    path.parent.mkdir(parents=True, exist_ok=True)
  except OSError as e:
    raise UserError(f"cannot create the folder {path.parent}: {e.strerror or e}; give a writable path") from None
  frames = render_frames(model, recording, fps, width, height, camera, overlays)
  first = next(frames)  # the GL check comes before the file is created
  writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (width, height))
  if not writer.isOpened():
    frames.close()
    raise UserError(f"cannot write the video {path}: OpenCV could not open it (is the folder writable?)")
  n = 0
  try:
    for img in itertools.chain([first], frames):
      writer.write(cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
      n += 1
  finally:
    frames.close()
    writer.release()
  if not path.is_file() or path.stat().st_size == 0:
    raise UserError(f"the video {path} is empty after writing: check the disk and the folder")
  cap = cv2.VideoCapture(str(path))
  ok = cap.isOpened()
  cap.release()
  if not ok:
    raise UserError(f"the video {path} was written but OpenCV cannot read it back (no mp4v codec?)")
  return VideoInfo(path, n, float(fps), width, height, n / float(fps))
