"""`omnistair loco train|eval|export` and `omnistair bench loco` (implementations in omnistair.tasks)."""

from __future__ import annotations

import json as _json
from typing import Literal

STOCK_TASK = "Mjlab-Velocity-Rough-Unitree-G1"


def train(task: str = "Omnistair-Stairs-Unitree-G1", num_envs: int = 4096, max_iterations: int = 12_000,
          minutes: float | None = None, log_dir: str = "logs/omnistair/g1_stairs", resume: str | None = None,
          device: str = "auto", seed: int = 42, num_steps_per_env: int | None = None,
          joint_torques_weight: float | None = None, json: bool = False) -> int:
  """PPO training of a stair task (rsl_rl through mjlab); optional wall-clock limit and resume.

  ``--joint-torques-weight`` overrides Table I's -0.2 on ||tau||^2 (see docs/loco.md: as printed
  it outweighs every other term; scripts/gpu_train.sh uses -2e-5).
  """
  from omnistair.tasks.tools import train as _train

  weights = None if joint_torques_weight is None else {"joint_torques": joint_torques_weight}
  s = _train(task, num_envs, max_iterations, minutes, log_dir, resume, device, seed, num_steps_per_env, weights)
  print(_json.dumps(s, indent=None if json else 2))
  return 0


def evaluate(checkpoint: str | None = None, policy: Literal["checkpoint", "zero"] = "checkpoint",
             task: str = "Omnistair-Stairs-Unitree-G1", heights: tuple[float, ...] = (0.05, 0.095, 0.14, 0.185, 0.23),
             tread: float = 0.3, duration_s: float = 10.0, repeats: int = 1, out_dir: str = "logs/omnistair/eval",
             device: str = "auto", plots: bool = True, settle_s: float = 0.5, json: bool = False) -> int:
  """Safe stepping rate vs stair height per direction (Fig. 3a) and velocity tracking (Fig. 3c)."""
  from omnistair.tasks.evaluation import evaluate as _evaluate

  if policy == "checkpoint" and checkpoint is None:
    raise SystemExit("give --checkpoint FILE or --policy zero")
  res = _evaluate(task=task, checkpoint=checkpoint if policy == "checkpoint" else None, heights=heights,
                  tread=tread, duration_s=duration_s, repeats=repeats, out_dir=out_dir, device=device, plots=plots,
                  settle_s=settle_s)
  print(_json.dumps(res) if json else _json.dumps(res, indent=2))
  return 0


def export(checkpoint: str, task: str = "Omnistair-Stairs-Unitree-G1", out: str | None = None,
           json: bool = False) -> int:
  """ONNX export with observation normalization and deployment metadata."""
  from omnistair.tasks.tools import export as _export

  print(_json.dumps(_export(checkpoint, task, out), indent=None if json else 2))
  return 0


def bench(task: str = "Omnistair-Stairs-Unitree-G1", stock_task: str = STOCK_TASK, num_envs: int = 16,
          steps: int = 50, warmup: int = 5, chunk: int = 10, threads: int = 1, device: str = "auto",
          json: bool = False) -> int:
  """Env-steps/s of the stair task and mjlab's stock rough task, same run and number of envs.

  Alternating rounds of ``chunk`` steps; medians over rounds; ``--threads 0`` keeps torch's default
  CPU intra-op thread count.
  """
  from omnistair.tasks.tools import bench as _bench

  res = _bench(task, stock_task, num_envs, steps, warmup, device, chunk=chunk, threads=threads or None)
  print(_json.dumps(res) if json else _json.dumps(res, indent=2))
  return 0
