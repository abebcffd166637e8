"""A recorded run (:mod:`omnistair.sim.run_recording`) in the browser, with viser: the robot, the terrain, the map
the policy saw and the footholds, on a timeline with a play button.

:func:`serve_recording` starts a viser server (its web client ships with the package: nothing is fetched) and
returns a :class:`BrowserView`. The scene is sent once: every MuJoCo geom of the default visible groups (0-2:
``scene.py``'s terrain, the G1's visual meshes; not its collision capsules) as a mesh (``mesh_vert`` /
``mesh_face`` simplified by vertex clustering, or a primitive built with trimesh) in its material's colour; an
infinite ground plane becomes a slab around the run. Then per frame only the poses of the geoms that move (from
``qpos`` by ``mj_kinematics``), the map (a point cloud of its 560 cell centres at their heights, at the true foot
frame, coloured by height; unmeasured cells grey) and the footholds so far (points coloured by hazard: green
safe, orange edge landing, red riser collision, magenta both).

GUI: a tick slider, Play/Pause, playback speed, "follow" (the camera of each browser moves with the pelvis),
and check boxes for the robot, the map and the footholds.
"""

from __future__ import annotations

import threading
import time

import mujoco
import numpy as np

from omnistair.errors import UserError
from omnistair.sim.run_recording import HAZARD_RGB, HAZARDS, RunRecording, check_model, height_rgb

VISIBLE_GROUPS = (0, 1, 2)
"""Geom groups drawn (MuJoCo's default visible ones)."""
CAMERA_OFFSET = np.array([1.6, -2.6, 0.9])
"""Where a browser's camera starts, from the pelvis (m, world frame): front right, a little above."""
CAMERA_LOOK_AT = np.array([0.0, 0.0, -0.3])
"""What it looks at, from the pelvis."""
GROUND_MARGIN = 4.0
"""An infinite plane is drawn as a slab this far (m) around the terrain and the run."""


def geom_mesh(model: mujoco.MjModel, g: int, plane_half: tuple[float, float] = (10.0, 10.0)
              ) -> tuple[np.ndarray, np.ndarray] | None:
  """(vertices [V, 3] float32, faces [F, 3] int32) of geom ``g`` in its own frame; None for kinds not drawn
  (height fields, SDFs). ``plane_half``: the half-size of an infinite plane."""
  import trimesh.creation as tc

  kind, size = int(model.geom_type[g]), model.geom_size[g]
  G = mujoco.mjtGeom
  if kind == G.mjGEOM_MESH:
    mid = int(model.geom_dataid[g])
    va, vn = int(model.mesh_vertadr[mid]), int(model.mesh_vertnum[mid])
    fa, fn = int(model.mesh_faceadr[mid]), int(model.mesh_facenum[mid])
    return model.mesh_vert[va:va + vn].astype(np.float32), model.mesh_face[fa:fa + fn].astype(np.int32)
  if kind == G.mjGEOM_PLANE:
    hx, hy = (size[0], size[1]) if size[0] > 0 and size[1] > 0 else plane_half
    m = tc.box(extents=(2 * hx, 2 * hy, 0.02))
    m.apply_translation((0, 0, -0.0101))  # the top a hair below z = 0 (no fight with terrain boxes' bottoms)
  elif kind == G.mjGEOM_BOX:
    m = tc.box(extents=2 * size)
  elif kind == G.mjGEOM_SPHERE:
    m = tc.icosphere(subdivisions=2, radius=size[0])
  elif kind == G.mjGEOM_ELLIPSOID:
    m = tc.icosphere(subdivisions=2, radius=1.0)
    m.apply_scale(size)
  elif kind == G.mjGEOM_CAPSULE:
    m = tc.capsule(height=2 * size[1], radius=size[0], count=(16, 16))
  elif kind == G.mjGEOM_CYLINDER:
    m = tc.cylinder(radius=size[0], height=2 * size[1], sections=24)
  else:
    return None
  return np.asarray(m.vertices, np.float32), np.asarray(m.faces, np.int32)


def simplify_mesh(vertices: np.ndarray, faces: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
  """Vertex clustering: the vertices in each ``cell``-sized cube merged into their mean, the faces that collapse
  (or repeat) dropped, the others' winding kept; ``cell`` <= 0: unchanged."""
  if cell <= 0 or len(faces) == 0:
    return vertices, faces
  _, inv, counts = np.unique(np.floor(vertices / cell).astype(np.int64), axis=0, return_inverse=True,
                             return_counts=True)
  inv = inv.reshape(-1)
  merged = np.zeros((counts.size, 3))
  np.add.at(merged, inv, vertices.astype(np.float64))
  merged /= counts[:, None]
  f = inv[faces]
  f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
  first = np.unique(np.sort(f, axis=1), axis=0, return_index=True)[1]
  return merged.astype(np.float32), f[np.sort(first)].astype(np.int32)


def geom_rgba(model: mujoco.MjModel, g: int) -> np.ndarray:
  """The colour a geom is drawn with: its material's when it has one, else its own (RGBA 0-1)."""
  mat = int(model.geom_matid[g])
  return model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g]


def _quat(xmat: np.ndarray) -> np.ndarray:
  q = np.empty(4)
  mujoco.mju_mat2Quat(q, np.asarray(xmat, np.float64).reshape(9))
  return q


def _ground_extent(model: mujoco.MjModel, data: mujoco.MjData, recording: RunRecording) -> tuple[np.ndarray, tuple]:
  """(centre xy, half sizes) of the slab drawn for an infinite plane: the world's other geoms and the run."""
  xy = [np.asarray(q[:2]) for q in recording.qpos]
  for g in range(model.ngeom):
    if model.geom_bodyid[g] == 0 and model.geom_type[g] != mujoco.mjtGeom.mjGEOM_PLANE:
      r = float(model.geom_rbound[g])
      xy += [data.geom_xpos[g][:2] - r, data.geom_xpos[g][:2] + r]
  pts = np.asarray(xy).reshape(-1, 2)
  lo, hi = pts.min(0) - GROUND_MARGIN, pts.max(0) + GROUND_MARGIN
  return (lo + hi) / 2, tuple((hi - lo) / 2)


class BrowserView:
  """A running viser server showing one recording. :attr:`url` to open; :meth:`stop` to close it."""

  def __init__(self, server, model: mujoco.MjModel, recording: RunRecording, loop: bool = True,
               mesh_cell: float = 0.003):
    self.server, self.model, self.recording, self.loop = server, model, recording, loop
    self.mesh_cell = mesh_cell
    self.url = f"http://{server.get_host()}:{server.get_port()}"
    self._data = mujoco.MjData(model)
    self._lock = threading.RLock()
    self._stop = threading.Event()
    self._playing = False
    self._index = -1
    self._n_footholds = -1
    self._pelvis = None
    self._build_scene()
    self._build_gui()
    self.show_frame(0)
    self._player = threading.Thread(target=self._play_loop, name="omnistair-browser-view", daemon=True)
    self._player.start()

  # ------------------------------------------------------------------------------------------- scene
  def _build_scene(self) -> None:
    m, d, rec, scene = self.model, self._data, self.recording, self.server.scene
    d.qpos[:] = rec.qpos[0]
    mujoco.mj_kinematics(m, d)
    centre, half = _ground_extent(m, d, rec)
    scene.set_up_direction("+z")
    scene.configure_environment_map(None)  # no HDR image to decode (slow in software WebGL): plain lights
    scene.add_light_hemisphere("/light/sky", sky_color=(255, 255, 255), ground_color=(90, 90, 100), intensity=1.2)
    self._moving: list[tuple[int, object]] = []
    for g in range(m.ngeom):
      rgba = geom_rgba(m, g)
      if int(m.geom_group[g]) not in VISIBLE_GROUPS or rgba[3] <= 0:
        continue
      mesh = geom_mesh(m, g, half)
      if mesh is None:
        continue
      if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
        mesh = simplify_mesh(*mesh, self.mesh_cell)
      static = int(m.body_weldid[m.geom_bodyid[g]]) == 0
      pos = d.geom_xpos[g].copy()
      if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE and not (m.geom_size[g][0] > 0 and m.geom_size[g][1] > 0):
        pos[:2] = centre
      name = f"/{'world' if static else 'robot'}/geom{g}"
      h = scene.add_mesh_simple(name, mesh[0], mesh[1], color=tuple(int(c * 255) for c in rgba[:3]),
                                opacity=None if rgba[3] >= 1 else float(rgba[3]), position=pos,
                                wxyz=_quat(d.geom_xmat[g]), cast_shadow=False, receive_shadow=False)
      if not static:
        self._moving.append((g, h))
    scene.add_grid("/world/grid", width=2 * half[0], height=2 * half[1], cell_size=0.5, section_size=1.0,
                   position=(centre[0], centre[1], 0.002), shadow_opacity=0.0)
    empty = np.zeros((1, 3), np.float32)
    self._map = scene.add_point_cloud("/map", empty, (128, 128, 128), point_size=0.04, point_shape="square",
                                      precision="float32", visible=False)
    self._feet = scene.add_point_cloud("/footholds", empty, (0, 0, 0), point_size=0.07, point_shape="circle",
                                       precision="float32", visible=False)
    self._camera_base = None
    self._initial_camera(np.asarray(rec.qpos[0][:3], np.float64))

  def _build_gui(self) -> None:
    gui, n = self.server.gui, len(self.recording)
    self._time = gui.add_markdown("t = 0.00 s")
    self._slider = gui.add_slider("tick", min=0, max=max(n - 1, 1), step=1, initial_value=0)
    self._slider.on_update(lambda _: self._show(int(self._slider.value)))
    self._play_button = gui.add_button("Play")
    self._play_button.on_click(lambda _: self.play() if not self._playing else self.pause())
    self._speed = gui.add_slider("speed", min=0.1, max=2.0, step=0.1, initial_value=1.0)
    self._follow = gui.add_checkbox("follow", initial_value=True)
    self._show_robot = gui.add_checkbox("robot", initial_value=True)
    self._show_map = gui.add_checkbox("map", initial_value=True)
    self._show_feet = gui.add_checkbox("footholds", initial_value=True)
    for box in (self._show_robot, self._show_map, self._show_feet):
      box.on_update(lambda _: self._show(self._index, force=True))

  # ------------------------------------------------------------------------------------------ frames
  @property
  def frame(self) -> int:
    """The tick shown."""
    return self._index

  def show_frame(self, i: int) -> None:
    """Show tick ``i`` (clipped to the recording)."""
    i = int(np.clip(i, 0, len(self.recording) - 1))
    if int(self._slider.value) == i:
      self._show(i)
    else:
      self._slider.value = i  # its callback shows it

  def set_visible(self, robot: bool | None = None, map: bool | None = None, footholds: bool | None = None) -> None:
    """Show or hide the robot, the map and the footholds (as the GUI's check boxes do)."""
    for box, v in ((self._show_robot, robot), (self._show_map, map), (self._show_feet, footholds)):
      if v is not None:
        box.value = bool(v)

  def _show(self, i: int, force: bool = False) -> None:
    with self._lock:
      if self._stop.is_set() or (i == self._index and not force):
        return
      m, d, rec = self.model, self._data, self.recording
      d.qpos[:] = rec.qpos[i]
      mujoco.mj_kinematics(m, d)
      with self.server.atomic():
        robot = bool(self._show_robot.value)
        for g, h in self._moving:
          if h.visible != robot:
            h.visible = robot
          if robot:
            h.position = d.geom_xpos[g]
            h.wxyz = _quat(d.geom_xmat[g])
        pts = rec.map_points(i) if self._show_map.value else None
        if pts is not None:
          h = rec.map_height[i].reshape(-1)
          self._map.points = pts.astype(np.float32)
          self._map.colors = height_rgb(np.where(rec.map_measured[i].reshape(-1), h, np.nan))
        self._map.visible = pts is not None
        self._show_footholds(rec.t[i], force)
        self._time.content = f"t = {rec.t[i]:.2f} s ({rec.mode[i] or 'no mode'})"
      pelvis = np.asarray(rec.qpos[i][:3], np.float64)
      self._follow_camera(pelvis)
      self._initial_camera(pelvis)
      self._index = i

  def _show_footholds(self, t: float, force: bool) -> None:
    pos, codes = self.recording.footholds_until(t)
    on = bool(self._show_feet.value) and len(pos) > 0
    if on and (force or len(pos) != self._n_footholds):
      self._feet.points = (pos + (0, 0, 0.02)).astype(np.float32)
      self._feet.colors = np.array([HAZARD_RGB[HAZARDS[c]] for c in codes], np.uint8)
    self._n_footholds = len(pos)
    self._feet.visible = on

  def _initial_camera(self, pelvis: np.ndarray) -> None:
    """The camera a browser starts with (and "Reset View" returns to) looks at ``pelvis``; moved when the pelvis
    is 0.25 m away from where it last looked (a message to every browser)."""
    if self._camera_base is not None and np.linalg.norm(pelvis - self._camera_base) < 0.25:
      return
    self._camera_base = pelvis.copy()
    self.server.initial_camera.position = tuple(pelvis + CAMERA_OFFSET)
    self.server.initial_camera.look_at = tuple(pelvis + CAMERA_LOOK_AT)

  def _follow_camera(self, pelvis: np.ndarray) -> None:
    prev, self._pelvis = self._pelvis, pelvis
    if prev is None or not self._follow.value:
      return
    delta = pelvis - prev
    for client in self.server.get_clients().values():
      if client.camera.update_timestamp != 0.0:  # the browser has told its camera
        client.camera.position = client.camera.position + delta  # viser moves look_at with it

  # ---------------------------------------------------------------------------------------- playback
  def play(self) -> None:
    self._playing = True
    self._play_button.label = "Pause"

  def pause(self) -> None:
    self._playing = False
    self._play_button.label = "Play"

  def _play_loop(self) -> None:
    rec, last = self.recording, time.perf_counter()
    sim_t = rec.t[0]
    while not self._stop.wait(1 / 30):
      now = time.perf_counter()
      if not self._playing:
        sim_t, last = rec.t[max(self._index, 0)], now
        continue
      sim_t += (now - last) * float(self._speed.value)
      last = now
      if sim_t > rec.t[-1]:
        if not self.loop:
          self.pause()
          continue
        sim_t = rec.t[0]
      self.show_frame(rec.tick_at(sim_t))

  def stop(self) -> None:
    """Stop playback and the server (idempotent)."""
    if self._stop.is_set():
      return
    self._stop.set()
    self._player.join(timeout=2.0)
    self.server.stop()

  def __enter__(self) -> "BrowserView":
    return self

  def __exit__(self, *exc) -> None:
    self.stop()


def serve_recording(model: mujoco.MjModel, recording: RunRecording, port: int = 8080, host: str = "127.0.0.1",
                    loop: bool = True, play: bool = False, mesh_cell: float = 0.003) -> BrowserView:
  """Start a viser server at ``host:port`` (the next free port when it is taken: see ``.url``) showing
  ``recording`` (qpos in ``model``'s layout); ``play`` starts playback; ``mesh_cell``: the meshes are simplified
  by vertex clustering in cubes this big (m; 0: sent as they are; the G1's 393k triangles become 130k at 3 mm).
  Returns the view (:meth:`~BrowserView.stop` closes it)."""
  check_model(model, recording)
  if not 1 <= int(port) <= 65535:
    raise UserError(f"port must be in 1..65535, got {port}")
  try:
    import viser
  except ImportError:
    raise UserError("the browser view needs viser: pip install viser (it comes with mjlab)") from None
  try:
    server = viser.ViserServer(host=host, port=int(port), verbose=False)
  except OSError as e:
    raise UserError(f"cannot serve the view on {host}:{port}: {e.strerror or e}; give another --host/--port") from None
  try:
    server.gui.configure_theme(control_width="small", show_share_button=False)
    view = BrowserView(server, model, recording, loop=loop, mesh_cell=mesh_cell)
  except BaseException:
    server.stop()
    raise
  if play:
    view.play()
  return view
