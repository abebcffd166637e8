"""The MP4 of a recorded run: a closed-loop G1 standing on flat ground, rendered offscreen (EGL or OSMesa), read
back with OpenCV; the robot is in the picture; the problems that are the user's are one-line UserErrors."""

import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from omnistair.errors import UsageError, UserError
from omnistair.sim import video
from omnistair.sim.run_recording import RunRecorder, RunRecording
from omnistair.terrain.spec import TerrainSpec

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "deploy"))  # the synthetic G1 policy
from g1_policy import write_policy  # noqa: E402

FLAT = TerrainSpec((), name="flat")
W, H = 320, 240


@pytest.fixture(scope="module")
def gl():
  try:
    return video.gl_backend()
  except UserError as e:
    pytest.skip(f"{e} (.ci/run installs it)")


@pytest.fixture(scope="module")
def standing(tmp_path_factory):
  """(physics model, recording) of 0.4 s of the closed loop on flat ground: the G1 ramps to its default pose."""
  from omnistair.sim.closed_loop import ClosedLoopCfg, ClosedLoopSim

  policy = write_policy(tmp_path_factory.mktemp("policy") / "policy.onnx")
  sim = ClosedLoopSim(policy, FLAT, ClosedLoopCfg(seconds=0.4, maps="gt"))
  rec = RunRecording()
  sim.run(RunRecorder(rec))
  return sim.model, rec


def _centre(img: np.ndarray) -> np.ndarray:
  h, w = img.shape[:2]
  return img[h // 6: 5 * h // 6, w // 3: 2 * w // 3].astype(np.float64)


def test_mp4_has_the_frames_and_shows_the_robot(gl, standing, tmp_path):
  model, rec = standing
  info = video.render_video(model, rec, tmp_path / "out" / "run.mp4", fps=25, width=W, height=H)
  n = len(video.frame_times(rec, 25))
  assert n == 10  # ticks 0 .. 0.38 s, a frame every 0.04 s
  assert (info.frames, info.width, info.height, info.path) == (n, W, H, tmp_path / "out" / "run.mp4")
  cap = cv2.VideoCapture(str(info.path))
  assert cap.isOpened() and int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == n and cap.get(cv2.CAP_PROP_FPS) == 25
  frames = []
  while True:
    ok, bgr = cap.read()
    if not ok:
      break
    frames.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
  cap.release()
  assert len(frames) == n and all(f.shape == (H, W, 3) for f in frames)
  shown = next(video.render_frames(model, rec, 25, W, H))
  empty = next(video.render_frames(model, rec, 25, W, H, robot=False))
  assert np.abs(_centre(frames[0]) - _centre(shown)).mean() < 6  # the file holds what was rendered (mp4v loss)
  diff = np.abs(_centre(shown) - _centre(empty)).max(axis=-1)
  assert (diff > 40).mean() > 0.05, "the robot is not in the centre of the picture"
  # the G1 is silver and black: grey pixels brighter than the ground appear where it is
  grey = (np.ptp(_centre(shown), axis=-1) < 20) & (_centre(shown).mean(axis=-1) > 150)
  assert grey.sum() > 100 and (np.ptp(_centre(empty), axis=-1) < 20).sum() > 0
  cv2.imwrite(str(tmp_path / "frame0.png"), cv2.cvtColor(frames[0], cv2.COLOR_RGB2BGR))


def test_the_camera_follows_the_pelvis(gl, standing):
  model, rec = standing
  moved = RunRecording(joint_names=rec.joint_names)
  for k, q in enumerate(rec.qpos[:10]):
    q = q.copy()
    q[0] += 2.0  # the robot two metres further along x: the same picture but for the ground
    moved.add_tick(rec.t[k], q)
  a = next(video.render_frames(model, rec, 25, W, H, overlays=False))
  b = next(video.render_frames(model, moved, 25, W, H, overlays=False))
  mask = np.abs(_centre(a) - _centre(np.asarray(next(video.render_frames(
    model, rec, 25, W, H, overlays=False, robot=False))))).max(axis=-1) > 40  # robot pixels of a
  assert mask.sum() > 100 and np.abs(_centre(a) - _centre(b)).max(axis=-1)[mask].mean() < 25


def test_bad_values_are_the_users(standing, tmp_path):
  model, rec = standing
  for kw, msg in (({"path": tmp_path / "a.avi"}, "must end in .mp4"), ({"fps": 0}, "fps must be positive"),
                  ({"width": 321}, "even number"), ({"camera": "nope"}, "camera 'nope' is not in the model")):
    args = {"path": tmp_path / "a.mp4", **kw}
    with pytest.raises(UsageError, match=msg):
      video.render_video(model, rec, **args)
  (tmp_path / "file").write_text("")
  with pytest.raises(UserError, match="cannot create the folder"):
    video.render_video(model, rec, tmp_path / "file" / "a.mp4")
  other = RunRecording()
  other.add_tick(0.0, np.zeros(7))
  with pytest.raises(UserError, match="qpos has 7 entries, the model 36"):
    video.render_video(model, other, tmp_path / "a.mp4")
  with pytest.raises(UserError, match="no ticks"):
    video.render_video(model, RunRecording(), tmp_path / "a.mp4")
  assert not (tmp_path / "a.mp4").exists()


def test_without_opengl_the_error_says_what_to_install(monkeypatch):
  monkeypatch.setattr(video, "_backend", None)
  monkeypatch.setattr(video, "_probe", lambda backend: False)
  monkeypatch.delenv("MUJOCO_GL", raising=False)
  with pytest.raises(UserError) as e:
    video.gl_backend()
  msg = str(e.value)
  assert "\n" not in msg and "MUJOCO_GL=egl and osmesa" in msg and "apt-get install libegl1" in msg
  assert "libosmesa6" in msg
  monkeypatch.setenv("MUJOCO_GL", "wgl")
  with pytest.raises(UserError, match="MUJOCO_GL=wgl cannot render offscreen"):
    video.gl_backend()
