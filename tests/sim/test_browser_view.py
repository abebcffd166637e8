"""The browser view of a recorded run: the viser server, its timeline and player, and (headless chromium, WebGL in
SwiftShader) a screenshot that shows the G1 on its stairs."""

import base64
import json
import shutil
import socket
import subprocess
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from omnistair.errors import UserError
from omnistair.perception.frames import FootFrame
from omnistair.sim.browser_view import BrowserView, geom_mesh, serve_recording
from omnistair.sim.deploy_eval import flight
from omnistair.sim.run_recording import RunRecording
from omnistair.sim.scene import build_scene

CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--window-size=800,600")
"""WebGL without a GPU: ANGLE on SwiftShader (with --disable-gpu alone the page says WebGL is unavailable)."""


def free_port() -> int:
  with socket.socket() as s:
    s.bind(("127.0.0.1", 0))
    return s.getsockname()[1]


@pytest.fixture(scope="module")
def scene():
  """(model, recording): the G1 standing 0.4 m before a flight of 0.15 m risers, walking 0.2 m along x; the map
  has the first riser ahead of it; a safe foothold and a riser collision."""
  terrain = flight(0.15, 0.3, False)
  model = build_scene(terrain)
  rec = RunRecording(terrain=terrain)
  q0 = np.zeros(model.nq)
  q0[2], q0[3] = 0.78, 1.0
  xs = np.array([-0.7 + (i + 0.5) * 0.05 for i in range(28)])
  for k in range(50):
    q = q0.copy()
    q[0] = 0.4 + 0.004 * k
    h = np.where(q[0] + xs >= 1.0, 0.15, 0.0)[:, None].repeat(20, 1)
    rec.add_tick(0.02 * k, q, h, FootFrame(q[0], 0.0, 0.0, 0.0), mode="policy")
  rec.add_foothold(0.2, "left", [0.45, 0.12, 0.0], 0.0, "safe")
  rec.add_foothold(0.6, "right", [0.55, -0.12, 0.0], 0.0, "riser")
  return model, rec


def test_server_timeline_and_player(scene):
  model, rec = scene
  port = free_port()
  view = serve_recording(model, rec, port=port)
  try:
    assert isinstance(view, BrowserView) and view.url == f"http://127.0.0.1:{port}"
    page = urllib.request.urlopen(view.url, timeout=10).read().decode()
    assert "<title>Viser</title>" in page  # the packaged client, nothing fetched from elsewhere
    assert view.frame == 0
    view.show_frame(30)
    assert view.frame == 30 and view._slider.value == 30
    xpos = {g: h.position.copy() for g, h in view._moving}
    assert len(xpos) >= 30  # the G1's visual meshes move; the terrain does not
    view.show_frame(10)
    assert any(abs(xpos[g][0] - h.position[0] - 0.08) < 1e-6 for g, h in view._moving)  # 20 ticks * 4 mm
    assert view._map.visible and view._map.points.shape == (560, 3)
    assert view._feet.visible and view._feet.points.shape == (1, 3)  # the second foothold comes at 0.6 s
    view.show_frame(49)
    assert view._feet.points.shape == (2, 3) and view._feet.colors[1].tolist() == [220, 30, 30]
    view.set_visible(robot=False, map=False)
    assert not any(h.visible for _, h in view._moving) and not view._map.visible
    view.set_visible(robot=True, map=True)
    view.show_frame(0)
    view.play()
    deadline = time.monotonic() + 5
    while view.frame < 5 and time.monotonic() < deadline:
      time.sleep(0.05)
    assert view.frame >= 5
    view.pause()
  finally:
    view.stop()
  view.stop()  # idempotent
  with socket.socket() as s:  # the port is free again
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.bind(("127.0.0.1", port))


def test_primitive_geoms_become_meshes():
  import mujoco

  m = mujoco.MjModel.from_xml_string("""<mujoco><worldbody><geom type="plane" size="0 0 1"/>
    <body><geom type="capsule" size="0.1 0.3"/><geom type="box" size="0.1 0.2 0.3"/>
    <geom type="cylinder" size="0.1 0.2"/><geom type="ellipsoid" size="0.1 0.2 0.3"/></body></worldbody></mujoco>""")
  extents = [np.ptp(geom_mesh(m, g, (5.0, 6.0))[0], axis=0) for g in range(m.ngeom)]
  np.testing.assert_allclose(extents[0], [10, 12, 0.02], atol=1e-6)
  np.testing.assert_allclose(extents[1], [0.2, 0.2, 0.8], atol=1e-3)
  np.testing.assert_allclose(extents[2], [0.2, 0.4, 0.6], atol=1e-6)
  np.testing.assert_allclose(extents[3], [0.2, 0.2, 0.4], atol=2e-3)
  np.testing.assert_allclose(extents[4], [0.2, 0.4, 0.6], atol=1e-3)


def test_bad_values_are_the_users(scene):
  model, rec = scene
  with pytest.raises(UserError, match="port must be in 1..65535"):
    serve_recording(model, rec, port=70000)
  other = RunRecording()
  other.add_tick(0.0, np.zeros(7))
  with pytest.raises(UserError, match="qpos has 7 entries"):
    serve_recording(model, other, port=free_port())


class Chromium:
  """Headless chromium driven over the DevTools protocol, in real time: ``--screenshot`` with
  ``--virtual-time-budget`` races viser's client (virtual time runs ahead of the socket; with the G1's meshes the
  shot came half loaded, or after the client had timed out and reconnected)."""

  def __init__(self, profile: Path):
    from websockets.sync.client import connect

    cmd = ["chromium", *CHROMIUM_FLAGS, f"--user-data-dir={profile}", "--remote-debugging-port=0",
           "--remote-allow-origins=*", "about:blank"]
    self.proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
      port_file, deadline = profile / "DevToolsActivePort", time.monotonic() + 60
      while not (port_file.is_file() and len(port_file.read_text().split()) >= 2):
        assert time.monotonic() < deadline and self.proc.poll() is None, "chromium did not start"
        time.sleep(0.1)
      port = int(port_file.read_text().split()[0])
      pages = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10))
      self.ws = connect([p for p in pages if p["type"] == "page"][0]["webSocketDebuggerUrl"], max_size=None)
    except BaseException:
      self.close()
      raise
    self._id = 0
    self.call("Emulation.setDeviceMetricsOverride", width=800, height=600, deviceScaleFactor=1, mobile=False)

  def call(self, method: str, **params) -> dict:
    self._id += 1
    self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
    while True:
      msg = json.loads(self.ws.recv(timeout=120))
      if msg.get("id") == self._id:
        assert "error" not in msg, msg
        return msg["result"]

  def capture(self) -> np.ndarray:
    import cv2

    png = base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])
    return cv2.cvtColor(cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)

  def settled(self, unlike: np.ndarray | None = None, timeout: float = 150.0) -> np.ndarray:
    """The page once two captures a second apart agree, its 3D view drawn (not blank) and, with ``unlike``, no
    longer that picture."""
    deadline, prev = time.monotonic() + timeout, None
    while time.monotonic() < deadline:
      time.sleep(1.0)
      img = self.capture()
      drawn = np.ptp(img[MID].reshape(-1, 3), axis=0).max() > 60
      changed = unlike is None or np.abs(img[MID].astype(int) - unlike[MID]).max() > 40
      if prev is not None and drawn and changed and np.array_equal(img, prev):
        return img
      prev = img
    raise AssertionError("the page did not settle")

  def close(self) -> None:
    if getattr(self, "ws", None) is not None:
      self.ws.close()
    self.proc.terminate()
    try:
      self.proc.wait(20)
    except subprocess.TimeoutExpired:
      self.proc.kill()
      self.proc.wait()


MID = (slice(150, 450), slice(250, 500))
"""The 3D view's middle (the panels sit at the top left and the right): the camera looks at the robot there."""


@pytest.mark.slow
def test_chromium_screenshot_shows_the_robot_on_its_terrain(scene, tmp_path):
  import cv2

  if shutil.which("chromium") is None:
    pytest.skip("chromium (Debian package) is not installed: .ci/run installs it")
  model, rec = scene
  view = serve_recording(model, rec, port=free_port())
  browser = None
  try:
    view.show_frame(25)
    browser = Chromium(tmp_path / "profile")
    browser.call("Page.navigate", url=view.url)
    shot = browser.settled()
    view.set_visible(robot=False)  # the connected page follows
    bare = browser.settled(unlike=shot)
  finally:
    if browser is not None:
      browser.close()
    view.stop()
  for name, img in (("shot", shot), ("bare", bare)):
    cv2.imwrite(str(tmp_path / f"{name}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
  assert shot.shape == (600, 800, 3)
  diff = np.abs(shot[MID].astype(int) - bare[MID].astype(int)).max(axis=-1)
  assert (diff > 40).mean() > 0.03, "the robot is not in the screenshot"
  # the G1 is silver and black: grey pixels where it is, lighter than the ground (scene.py: 0.35-0.40 grey)
  robot = shot[MID][diff > 40].astype(int)
  assert (np.ptp(robot, axis=-1) < 25).mean() > 0.5 and (robot.mean(axis=-1) > 150).sum() > 200
  # the terrain: the stairs' tan (scene.py TERRAIN_RGBA, lit) and the map's cells (height_rgb 0 and 0.15 m)
  px = bare.reshape(-1, 3).astype(int)
  tan = (px[:, 0] - px[:, 2] > 8) & (px[:, 0] > 100) & (px[:, 0] < 230) & (np.abs(px[:, 0] - px[:, 1]) < 20)
  assert tan.mean() > 0.05, "no stairs in the screenshot"
  for colour in ((60, 190, 80), (240, 220, 40)):
    assert (np.abs(px - colour).max(axis=-1) < 40).sum() > 200, f"no map cells of colour {colour}"
