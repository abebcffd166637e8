"""Safe stepping evaluation (paper Sec. IV-B-1, Fig. 5 (a) and (c)).

One env per (stair height, ascent/descent, direction, repeat) on a dedicated grid of pyramid
stairs with a fixed tread; each env keeps a fixed command (forward/backward 0.7 m/s, lateral
0.5 m/s) and stops counting after its first fall. Every touchdown is one footstep; it is
hazardous on a riser collision (a foot-terrain contact normal steeper than 60 deg during its
swing) or an edge landing (more than 50% of the sole unsupported at touchdown).
"""

from __future__ import annotations

import math
from pathlib import Path

import torch

from mjlab.managers.scene_entity_config import SceneEntityCfg
from mjlab.sensor import ContactMatch, ContactSensorCfg
from mjlab.tasks.registry import load_env_cfg
from mjlab.tasks.velocity.mdp import UniformVelocityCommandCfg
from omnistair import strict_json
from omnistair.tasks.mdp.observations import FEET_SITES, base_yaw, get_height_field
from omnistair.tasks.mdp.terrains import RandomTreadInvertedPyramidStairsCfg, RandomTreadPyramidStairsCfg
from omnistair.tasks.safety import FootstepHazardCounter, SoleCfg, riser_contact, sole_points, unsupported_fraction
from omnistair.tasks.tools import load_policy, make_env, make_runner, pick_device

DIRECTIONS = {"forward": (0.7, 0.0), "backward": (-0.7, 0.0), "lateral": (0.0, 0.5)}
"""Commands of Fig. 5 (m/s, base frame)."""
TRACKING_HEIGHT = 0.15
TRACKING_SPEED = 0.7


def eval_env_cfg(task: str, heights: tuple[float, ...], tread: float):
  """The task's play config on an eval grid: rows = stair heights, columns = (ascent, descent)."""
  cfg = load_env_cfg(task, play=True)
  gen = cfg.scene.terrain.terrain_generator
  lo, hi = float(min(heights)), float(max(heights))
  common = dict(step_height_range=(lo, hi), tread_range=(tread, tread), platform_width=2.0, border_width=0.5)
  gen.sub_terrains = {"ascent": RandomTreadInvertedPyramidStairsCfg(**common),
                      "descent": RandomTreadPyramidStairsCfg(**common)}
  gen.num_rows = len(heights)
  gen.curriculum = True
  gen.seed = 0
  cfg.events.pop("randomize_terrain", None)
  cfg.events["reset_base"].params["pose_range"] = {"x": (0.0, 0.0), "y": (0.0, 0.0), "z": (0.01, 0.01),
                                                   "yaw": (0.0, 0.0)}
  cmd = cfg.commands["twist"]
  assert isinstance(cmd, UniformVelocityCommandCfg)
  cmd.resampling_time_range = (1e9, 1e9)
  cmd.heading_command = False
  cmd.ranges.heading = None
  cmd.rel_standing_envs = cmd.rel_heading_envs = cmd.rel_world_envs = cmd.rel_forward_envs = 0.0
  cmd.init_velocity_prob = 0.0
  cfg.scene.sensors = tuple(cfg.scene.sensors) + (ContactSensorCfg(
    name="feet_terrain_normals",
    primary=ContactMatch(mode="subtree", pattern=r"^(left_ankle_roll_link|right_ankle_roll_link)$", entity="robot"),
    secondary=ContactMatch(mode="body", pattern="terrain"),
    fields=("found", "normal"), reduce="mindist", num_slots=4),)
  cfg.episode_length_s = 1e9
  return cfg


def _heights_of_rows(heights: tuple[float, ...]) -> list[float]:
  lo, hi = float(min(heights)), float(max(heights))
  n = len(heights)
  return [lo + (hi - lo) * r / max(n - 1, 1) for r in range(n)]


def evaluate(task: str, checkpoint: str | None, heights: tuple[float, ...], tread: float, duration_s: float,
             repeats: int, out_dir: str, device: str = "auto", plots: bool = True, settle_s: float = 0.5) -> dict:
  """Run the evaluation; footsteps are counted after ``settle_s`` (the spawn drop is no step)."""
  device = pick_device(device)
  heights = tuple(sorted(heights))
  row_heights = _heights_of_rows(heights)  # the generator spaces risers linearly between min and max
  layout = [(r, c, d) for r in range(len(heights)) for c in range(2) for d in DIRECTIONS for _ in range(repeats)]
  n = len(layout)
  env = make_env(task, n, device, play=True, env_cfg=eval_env_cfg(task, heights, tread))
  terrain = env.scene.terrain
  rows = torch.tensor([x[0] for x in layout], device=device)
  cols = torch.tensor([x[1] for x in layout], device=device)
  terrain.terrain_levels[:] = rows
  terrain.terrain_types[:] = cols
  terrain.env_origins[:] = terrain.terrain_origins[rows, cols]
  cmds = torch.tensor([DIRECTIONS[x[2]] for x in layout], device=device)
  policy = None
  if checkpoint is not None:
    runner, _ = make_runner(env, task, None, device, {"logger": "tensorboard", "upload_model": False})
    load_policy(runner, checkpoint, task, device)
    policy = runner.get_inference_policy(device=device)
  obs, _ = env.reset()
  cmd_term = env.command_manager.get_term("twist")

  def set_command():
    cmd_term.vel_command_b[:, :2] = cmds
    cmd_term.vel_command_b[:, 2] = 0.0

  set_command()
  obs = env.observation_manager.compute()
  robot = env.scene["robot"]
  feet = SceneEntityCfg("robot", site_names=FEET_SITES)
  feet.resolve(env.scene)
  contact = env.scene["feet_ground_contact"]
  normals = env.scene["feet_terrain_normals"]
  hf = get_height_field(env)
  sole = SoleCfg()
  counter = FootstepHazardCounter(n, 2, device, sole)
  active = torch.ones(n, dtype=torch.bool, device=device)
  track_ids = [i for i, (r, c, d) in enumerate(layout)
               if c == 0 and d == "forward" and abs(row_heights[r] - TRACKING_HEIGHT) == min(
                 abs(h - TRACKING_HEIGHT) for h in row_heights)]
  vel_trace: list[float] = []
  num_act = env.action_manager.total_action_dim
  steps = int(math.ceil(duration_s / env.step_dt))
  with torch.inference_mode():
    for k in range(steps):
      if policy is None:
        act = torch.zeros(n, num_act, device=device)
      else:
        from tensordict import TensorDict
        td = TensorDict({k: v for k, v in obs.items()}, batch_size=[n])
        act = policy(td)
      obs, _, term, _, _ = env.step(act)
      set_command()
      active &= ~term
      nd = normals.data
      f_n = nd.normal.view(n, 2, -1, 3)
      f_found = nd.found.view(n, 2, -1)
      riser = riser_contact(f_n, f_found, sole.riser_normal_z) & active.unsqueeze(-1)
      first = contact.compute_first_contact(dt=env.step_dt)
      site_pos = robot.data.site_pos_w[:, feet.site_ids]
      site_yaw = base_yaw(robot.data.site_quat_w[:, feet.site_ids].reshape(-1, 4)).view(n, 2)
      pts = sole_points(site_pos, site_yaw, sole)
      frac = unsupported_fraction(site_pos[..., 2], hf.sample(pts), sole.support_tol)
      counting = active if k * env.step_dt >= settle_s else torch.zeros_like(active)
      counter.update(first, riser & counting.unsqueeze(-1), frac, counting)
      if track_ids:
        vel_trace.append(float(robot.data.root_link_lin_vel_b[track_ids, 0].mean()))
  steps_e, haz_e = counter.steps.sum(-1), counter.hazards.sum(-1)
  riser_e, edge_e = counter.riser.sum(-1), counter.edge.sum(-1)
  result: dict = {"task": task, "policy": "zero" if checkpoint is None else checkpoint, "device": device,
                  "tread": tread, "duration_s": duration_s, "settle_s": settle_s, "repeats": repeats,
                  "safe_stepping": {}}
  for d in DIRECTIONS:
    for c, kind in enumerate(("ascent", "descent")):
      rows_out = []
      for r, h in enumerate(row_heights):
        ids = [i for i, x in enumerate(layout) if x == (r, c, d)]
        s, hz = float(steps_e[ids].sum()), float(haz_e[ids].sum())
        rows_out.append({"height": round(h, 4), "steps": int(s), "hazards": int(hz),
                         "riser_collisions": int(riser_e[ids].sum()), "edge_landings": int(edge_e[ids].sum()),
                         "safe_rate": (1.0 - hz / s) if s > 0 else None,
                         "fell": int((~active[ids]).sum())})
      result["safe_stepping"][f"{d}_{kind}"] = rows_out
  result["velocity_tracking"] = {"stair_height": row_heights[layout[track_ids[0]][0]] if track_ids else None,
                                 "command": TRACKING_SPEED, "dt": env.step_dt, "vx": vel_trace}
  out = Path(out_dir)
  out.mkdir(parents=True, exist_ok=True)
  (out / "loco_eval.json").write_text(strict_json.dumps(result, indent=2))
  if plots:
    _plot(result, out)
  env.close()
  return result


def _plot(result: dict, out: Path) -> None:
  import matplotlib

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt

  from omnistair.viz import safe_stepping_figure

  safe_stepping_figure(out / "safe_stepping.png", {"policy": result["safe_stepping"]}, DIRECTIONS)
  vt = result["velocity_tracking"]
  fig, ax = plt.subplots(figsize=(6, 3))
  t = [i * vt["dt"] for i in range(len(vt["vx"]))]
  ax.plot(t, vt["vx"], label="base vx")
  ax.axhline(vt["command"], color="k", ls="--", label="command")
  ax.set_xlabel("time (s)")
  ax.set_ylabel("m/s")
  ax.legend()
  fig.tight_layout()
  fig.savefig(out / "velocity_tracking.png", dpi=100)
  plt.close(fig)
