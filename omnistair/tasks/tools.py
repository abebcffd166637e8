"""Training, export and throughput benchmark of the stair tasks (mjlab / rsl_rl side of the CLI)."""

from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import asdict
from pathlib import Path

import torch

import mjlab  # noqa: F401  (registers tasks through the entry points)
from mjlab.envs import ManagerBasedRlEnv
from mjlab.rl import RslRlVecEnvWrapper
from mjlab.rl.exporter_utils import attach_metadata_to_onnx, get_base_metadata
from mjlab.tasks.registry import list_tasks, load_env_cfg, load_rl_cfg, load_runner_cls
from mjlab.tasks.velocity.rl import VelocityOnPolicyRunner
from omnistair import strict_json
from omnistair.errors import InputFileError, UsageError
from omnistair.grid import GRID
from omnistair.tasks.policy_metadata import policy_metadata


def check_task(task: str) -> None:
  """UsageError naming the registered task ids unless ``task`` is one."""
  tasks = list_tasks()
  if task not in tasks:
    import difflib

    close = difflib.get_close_matches(task, tasks, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    raise UsageError(f"unknown task {task!r}{hint}; registered tasks: {', '.join(tasks)}")


def pick_device(device: str = "auto") -> str:
  """'auto' -> 'cuda:0' when CUDA is available, else 'cpu'; a CUDA device without CUDA is a UsageError."""
  if device == "auto":
    return "cuda:0" if torch.cuda.is_available() else "cpu"
  if device.startswith("cuda") and not torch.cuda.is_available():
    raise UsageError(f"--device {device}: this torch build or machine has no CUDA (use --device cpu or auto)")
  try:
    torch.device(device)
  except RuntimeError as e:
    raise UsageError(f"--device {device!r}: not a torch device ({e})") from e
  return device


def make_env(task: str, num_envs: int, device: str, play: bool = False, seed: int | None = None,
             env_cfg=None) -> ManagerBasedRlEnv:
  cfg = env_cfg if env_cfg is not None else load_env_cfg(task, play=play)
  cfg.scene.num_envs = num_envs
  if seed is not None:
    cfg.seed = seed
  return ManagerBasedRlEnv(cfg=cfg, device=device)


def make_runner(env: ManagerBasedRlEnv, task: str, log_dir: str | None, device: str,
                overrides: dict | None = None):
  agent = load_rl_cfg(task)
  for k, v in (overrides or {}).items():
    setattr(agent, k, v)
  cls = load_runner_cls(task) or VelocityOnPolicyRunner
  wrapped = RslRlVecEnvWrapper(env, clip_actions=agent.clip_actions)
  return cls(wrapped, asdict(agent), log_dir, device), agent


def load_policy(runner, checkpoint: str, task: str, device: str, what: str = "--checkpoint"):
  """``runner.load(checkpoint)``, returning the checkpoint's ``infos``; a checkpoint whose networks do
  not fit ``task`` is an InputFileError."""
  try:
    return runner.load(checkpoint, map_location=device)
  except (RuntimeError, KeyError, ValueError) as e:
    first = " ".join(str(e).split())[:300]
    raise InputFileError(f"{what} {checkpoint}: does not fit task {task} ({type(e).__name__}: {first})") from e


def terrain_state(terrain) -> dict[str, torch.Tensor]:
  """The per-env curriculum state (level and type of every env), saved in each checkpoint's ``infos``."""
  return {"terrain_levels": terrain.terrain_levels.detach().cpu().clone(),
          "terrain_types": terrain.terrain_types.detach().cpu().clone()}


def restore_terrain_levels(terrain, levels: torch.Tensor, types: torch.Tensor) -> None:
  """Put the envs back on saved curriculum levels (their origins follow); levels beyond the grid are clipped.

  With as many envs as were saved, each env gets its saved level and type. Otherwise each env keeps
  its type (terrain column) and takes the saved levels of that column in turn, so that every column
  keeps its distribution of levels (a column nobody was saved on keeps its levels).
  """
  dev = terrain.terrain_levels.device
  rows, cols = terrain.terrain_origins.shape[:2]
  levels = levels.to(dev).long().clamp(0, rows - 1)
  types = types.to(dev).long()
  if levels.shape == terrain.terrain_levels.shape and bool(((types >= 0) & (types < cols)).all()):
    terrain.terrain_levels[:] = levels
    terrain.terrain_types[:] = types
  else:
    for t in terrain.terrain_types.unique():
      dst = (terrain.terrain_types == t).nonzero().squeeze(-1)
      src = levels[types == t]
      if src.numel():
        terrain.terrain_levels[dst] = src[torch.arange(dst.numel(), device=dev) % src.numel()]
  terrain.env_origins[:] = terrain.terrain_origins[terrain.terrain_levels, terrain.terrain_types]


def resume_training(runner, env: ManagerBasedRlEnv, checkpoint: str, task: str, device: str) -> None:
  """Continue training from ``checkpoint``: networks with their observation normalizers, Adam's state and
  learning rate (rsl_rl's load), the next iteration number (a checkpoint's ``iter`` is its last finished
  iteration), and the terrain levels saved with it (``terrain_state``), onto which all envs are reset.

  mjlab's load restores the env's step counter too; the reset runs at counter 0, as the env's first
  reset did, so that the terrain curriculum moves no level for robots not yet at their new origins.
  """
  infos = load_policy(runner, checkpoint, task, device, "--resume")
  runner.current_learning_iteration += 1
  if isinstance(infos, dict) and "terrain_levels" in infos and "terrain_types" in infos:
    restore_terrain_levels(env.scene.terrain, infos["terrain_levels"], infos["terrain_types"])
    counter, env.common_step_counter = env.common_step_counter, 0
    env.reset()
    env.common_step_counter = counter


class _TimeUp(Exception):
  pass


def _mean(values) -> float:
  """Mean of a sequence, NaN when empty."""
  values = list(values)
  return float(sum(values) / len(values)) if values else float("nan")


def _finite_or_none(x: float) -> float | None:
  return x if math.isfinite(x) else None


def train(task: str, num_envs: int, max_iterations: int, minutes: float | None, log_dir: str,
          resume: str | None = None, device: str = "auto", seed: int = 42,
          num_steps_per_env: int | None = None, reward_weights: dict[str, float] | None = None) -> dict:
  """PPO on a stair task; writes checkpoints, the ONNX policy and the terrain-level curve to log_dir.

  At every checkpoint the deploy-ready ONNX policy (:func:`write_policy_onnx`, what `loco export` writes)
  replaces the one mjlab's runner writes beside it, ``<log_dir>/<log_dir name>.onnx``; the summary's
  ``onnx`` names it (``onnx_error`` says why not, for a task whose metadata cannot be read).

  ``reward_weights`` overrides term weights by name (e.g. ``{"joint_torques": -2e-5}``).
  """
  device = pick_device(device)
  out = Path(log_dir)
  out.mkdir(parents=True, exist_ok=True)
  env_cfg = load_env_cfg(task)
  for name, weight in (reward_weights or {}).items():
    if name not in env_cfg.rewards:
      raise KeyError(f"unknown reward term {name!r}; terms are {sorted(env_cfg.rewards)}")
    env_cfg.rewards[name].weight = float(weight)
  env = make_env(task, num_envs, device, seed=seed, env_cfg=env_cfg)
  overrides = {"seed": seed, "logger": "tensorboard", "upload_model": False}
  if num_steps_per_env is not None:
    overrides["num_steps_per_env"] = num_steps_per_env
  runner, agent = make_runner(env, task, str(out), device, overrides)
  terrain = env.scene.terrain
  if resume:
    resume_training(runner, env, resume, task, device)
  save = runner.save
  policy_onnx = out / f"{out.name}.onnx"  # where mjlab's runner leaves its ONNX, without omnistair's metadata
  onnx_state: dict = {"meta": None, "error": None}

  def save_with_terrain_and_policy(path, infos=None):
    """The checkpoint with the curriculum state, then the deploy-ready ONNX over mjlab's (its metadata
    read once: the env's configuration does not change while it trains)."""
    save(path, {**(infos or {}), **terrain_state(terrain)})
    if onnx_state["error"] is None:
      try:
        onnx_state["meta"] = write_policy_onnx(runner, env, task, policy_onnx, onnx_state["meta"])
      except Exception as e:  # a task the onboard runtime cannot run: training goes on, as after mjlab's own export
        onnx_state["error"] = f"{type(e).__name__}: {' '.join(str(e).split())[:200]}"

  runner.save = save_with_terrain_and_policy
  # Training curve: mean terrain level of all envs after each iteration (Fig. 5 (b)), and the mean
  # return and length of the last 100 finished episodes (NaN before the first one ends).
  curve: list[tuple[int, float, float, float]] = []
  log_fn = runner.logger.log
  t0 = time.time()
  steps_per_it = num_envs * agent.num_steps_per_env

  def log(**kw):
    log_fn(**kw)
    lg = runner.logger
    curve.append((int(kw["it"]), float(terrain.terrain_levels.float().mean()),
                  _mean(getattr(lg, "rewbuffer", ())), _mean(getattr(lg, "lenbuffer", ()))))
    if minutes is not None and time.time() - t0 > minutes * 60:
      raise _TimeUp

  runner.logger.log = log
  try:
    runner.learn(num_learning_iterations=max_iterations, init_at_random_ep_len=True)
  except _TimeUp:
    runner.save(str(out / f"model_{runner.current_learning_iteration}.pt"))
    runner.logger.stop_logging_writer()
  wall = time.time() - t0
  with open(out / "terrain_levels.csv", "w", newline="") as f:
    w = csv.writer(f)
    w.writerow(["iteration", "mean_terrain_level", "mean_episode_return", "mean_episode_length"])
    w.writerows(curve)
  ckpts = sorted(out.glob("model_*.pt"), key=lambda p: int(p.stem.split("_")[1]))
  summary = {
    "task": task, "device": device, "num_envs": num_envs, "iterations": len(curve),
    "reward_weight_overrides": dict(reward_weights or {}),
    "last_iteration": runner.current_learning_iteration, "wall_s": wall,
    "env_steps_per_s": len(curve) * steps_per_it / wall if wall > 0 else 0.0,
    "final_terrain_level": curve[-1][1] if curve else None,
    "final_mean_episode_return": _finite_or_none(curve[-1][2]) if curve else None,
    "final_mean_episode_length": _finite_or_none(curve[-1][3]) if curve else None,
    "checkpoint": str(ckpts[-1]) if ckpts else None,
    "onnx": str(policy_onnx) if onnx_state["meta"] is not None else None,
  }
  if onnx_state["error"] is not None:
    summary["onnx_error"] = onnx_state["error"]
  (out / "summary.json").write_text(strict_json.dumps(summary, indent=2))
  env.close()
  return summary


def deployment_metadata(env: ManagerBasedRlEnv, task: str) -> dict:
  """mjlab's base metadata (joints, PD gains, default pose, action scale, obs terms) plus the map layout."""
  meta = get_base_metadata(env, task)
  om = env.observation_manager
  groups = {g: {"terms": om.active_terms[g], "dims": [list(d) for d in om.group_obs_term_dim[g]]}
            for g in ("actor", "actor_map")}
  meta.update({
    "task": task,
    "policy_dt": float(env.step_dt),
    "observation_layout": json.dumps(groups),
    "map_grid": json.dumps({"nx": GRID.nx, "ny": GRID.ny, "resolution": GRID.resolution,
                            "x_min": GRID.x_min, "y_min": GRID.y_min, "frame": "foot frame F",
                            "index": "map[i, j], i along +x (forward), j along +y (left)"}),
    "map_history": int(om.get_term_cfg("actor_map", "height_map").history_length),
    "map_history_order": "oldest first (mjlab circular buffer)",
  })
  return meta


def write_policy_onnx(runner, env: ManagerBasedRlEnv, task: str, path: Path, meta: dict | None = None) -> dict:
  """Write the deploy-ready ONNX policy of ``runner`` to ``path``: the actor with its observation
  normalization baked in (rsl_rl's export) and the deployment metadata of ``env`` (``meta``: that
  metadata computed before, :func:`deployment_metadata` and :func:`policy_metadata` otherwise), what
  ``omnistair deploy`` reads. Returns the metadata."""
  if meta is None:
    meta = {**deployment_metadata(env, task), **policy_metadata(env, task)}
  path.parent.mkdir(parents=True, exist_ok=True)
  runner.export_policy_to_onnx(str(path.parent), path.name)
  attach_metadata_to_onnx(str(path), meta)
  return meta


def export(checkpoint: str, task: str, out: str | None = None, device: str = "cpu") -> dict:
  """ONNX policy (observation normalization baked in) with deployment metadata (:func:`write_policy_onnx`)."""
  env = make_env(task, 1, device, play=True)
  runner, _ = make_runner(env, task, None, device, {"logger": "tensorboard", "upload_model": False})
  load_policy(runner, checkpoint, task, device)
  path = Path(out) if out else Path(checkpoint).with_suffix(".onnx")
  meta = write_policy_onnx(runner, env, task, path)
  policy = runner.alg.get_policy().as_onnx(verbose=False)
  env.close()
  return {"onnx": str(path), "inputs": list(policy.input_names), "metadata_keys": sorted(meta)}


def _timed_steps(env: ManagerBasedRlEnv, act: torch.Tensor, n: int, device: str) -> float:
  if device.startswith("cuda"):
    torch.cuda.synchronize()
  t = time.perf_counter()
  for _ in range(n):
    env.step(act)
  if device.startswith("cuda"):
    torch.cuda.synchronize()
  return time.perf_counter() - t


def _median(xs: list[float]) -> float:
  s = sorted(xs)
  n = len(s)
  return s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2])


def bench(task: str, stock_task: str, num_envs: int, steps: int, warmup: int, device: str = "auto",
          chunk: int = 10, threads: int | None = 1) -> dict:
  """Env-steps/s of both tasks (zero actions) in one process with the same number of envs.

  The timed steps run in rounds: each round steps both tasks ``chunk`` steps, in alternating
  order (ours first on even rounds, stock first on odd ones), so that load from other processes
  and slow drift hit both alike. Reported rates use the median per-step time over the rounds;
  ``step_time_ratio`` is their ratio and ``round_ratios`` the per-round ratios (the spread).
  Warm-up steps (kernel compilation, first resets) are not timed. ``threads`` sets torch's CPU
  intra-op threads for the run (None keeps torch's default): on a few shared cores, a parallel
  region waits for a busy core, which costs milliseconds per op and swamps the measurement.
  """
  device = pick_device(device)
  if threads is not None and threads > 0:
    torch.set_num_threads(threads)
  envs = [make_env(t, num_envs, device) for t in (task, stock_task)]
  acts = []
  for env in envs:
    env.reset()
    acts.append(torch.zeros(num_envs, env.action_manager.total_action_dim, device=device))
    _timed_steps(env, acts[-1], warmup, device)
  per_step: list[list[float]] = [[], []]  # seconds per env step, per round
  done, rnd = 0, 0
  while done < steps:
    n = min(chunk, steps - done)
    for k in ((0, 1) if rnd % 2 == 0 else (1, 0)):
      per_step[k].append(_timed_steps(envs[k], acts[k], n, device) / n)
    done += n
    rnd += 1
  for env in envs:
    env.close()
  t_ours, t_stock = _median(per_step[0]), _median(per_step[1])
  ratios = [a / b for a, b in zip(per_step[0], per_step[1])]
  return {"task": task, "stock_task": stock_task, "device": device, "num_envs": num_envs, "steps": steps,
          "chunk": chunk, "rounds": rnd, "threads": torch.get_num_threads(),
          "steps_per_s": num_envs / t_ours, "stock_steps_per_s": num_envs / t_stock,
          "step_time_ratio": t_ours / t_stock,
          "step_ms": {"ours": [1e3 * x for x in per_step[0]], "stock": [1e3 * x for x in per_step[1]]},
          "round_ratios": ratios,
          "ratio_spread": {"min": min(ratios), "median": _median(ratios), "max": max(ratios)}}

