"""What a run of the onboard controller reports: percentile summaries, transitions, perception counts and the
per-tick timeline CSVs (numpy only).

The closed-loop simulation (``deploy sim``, ``deploy eval``, ``bench deploy``), the controller on the wire
(``deploy run``), the simulated G1 on DDS (``deploy bridge``) and the mapping benches summarize their
timings with :func:`percentiles`; the two timelines (:func:`write_sim_timeline`, :func:`write_wire_timeline`)
are written by one CSV writer.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

SUMMARY_KEYS = ("n", "mean", "p50", "p99", "max")
"""The statistics of a stage time (ms) in the JSON of every deploy command."""
PERCEPTION_MAP_KEYS = ("fused_frames", "points_fused", "extractions", "resets")
"""The rolling map's counters the JSON's ``perception`` carries beside the onboard perception's own."""

_STATISTICS = {"mean": np.mean, "median": np.median, "p50": lambda a: np.percentile(a, 50),
               "p99": lambda a: np.percentile(a, 99), "max": np.max}


def percentiles(values, keys: Sequence[str] = SUMMARY_KEYS, scale: float = 1.0, prefix: str = "",
                suffix: str = "") -> dict:
  """The statistics ``keys`` of ``values`` (each times ``scale``), named ``prefix + key + suffix``: ``n`` (the
  count, named as is), ``mean``, ``median``, ``p50``, ``p99``, ``max``; None for every statistic but ``n``
  when there are no values."""
  a = np.asarray(values, np.float64).reshape(-1)
  if scale != 1.0:
    a = a * scale
  out = {}
  for k in keys:
    if k == "n":
      out["n"] = int(a.size)
    else:
      out[prefix + k + suffix] = float(_STATISTICS[k](a)) if a.size else None
  return out


def transitions_json(transitions, t0: float = 0.0) -> list[dict]:
  """The supervisor's transitions as the JSON lists them, times from ``t0``."""
  return [{"t": tr.t - t0, "from": tr.src, "to": tr.dst, "cause": tr.cause} for tr in transitions]


def perception_json(perception, fusion_stats: dict | None = None) -> dict:
  """The onboard perception's counters, the rolling map's of :data:`PERCEPTION_MAP_KEYS`, and those of the
  fusion thread (``fusion_`` prefixed) when given."""
  out = {**perception.stats, **{k: v for k, v in perception.map.stats.items() if k in PERCEPTION_MAP_KEYS}}
  if fusion_stats:
    out.update({"fusion_" + k: v for k, v in fusion_stats.items()})
  return out


# ------------------------------------------------------------------------------------------ timelines
SIM_TIMELINE_COLUMNS = ("t", "mode", "x", "y", "z", "yaw", "cmd_vx", "cmd_vy", "cmd_wz", "map_age", "extract_ms",
                        "egau_ms", "policy_ms", "tick_ms", "deadline_miss")
"""``deploy sim``'s timeline.csv: per tick the time, mode, true base pose, velocity command, map age, stage times."""
WIRE_TIMELINE_COLUMNS = ("t", "mode", "cmd_vx", "cmd_vy", "cmd_wz", "state_age", "odom_age", "map_age", "tick_ms",
                         "late_ms")
"""``deploy run``'s timeline.csv: per tick the time, mode, velocity command, input ages, tick time, lateness."""


def _fmt(v, spec: str) -> str:
  return "" if v is None else format(v, spec)


def write_csv(path: Path, columns: Sequence[str], rows: Iterable[list]) -> None:
  """A CSV file of a header row and ``rows``."""
  with open(path, "w", newline="") as f:
    w = csv.writer(f)
    w.writerow(columns)
    w.writerows(rows)


def write_sim_timeline(path: Path, ticks, base_poses) -> None:
  """:data:`SIM_TIMELINE_COLUMNS`, one row per tick record and true base pose ([x, y, z, yaw])."""
  write_csv(path, SIM_TIMELINE_COLUMNS, (
    [_fmt(r.t, ".3f"), r.mode, *(_fmt(v, ".4f") for v in p), *(_fmt(v, ".3f") for v in r.velocity_command),
     _fmt(None if r.policy_map is None else r.policy_map.age, ".3f"), _fmt(r.extract_ms, ".3f"),
     _fmt(r.recon_ms, ".3f"), _fmt(r.policy_ms, ".3f"), _fmt(r.total_ms, ".3f"), int(r.deadline_miss)]
    for r, p in zip(ticks, base_poses)))


def write_wire_timeline(path: Path, records: list[dict]) -> None:
  """:data:`WIRE_TIMELINE_COLUMNS`, one row per record of the controller on the wire."""
  write_csv(path, WIRE_TIMELINE_COLUMNS, (
    [_fmt(r["t"], ".4f"), r["mode"], *(_fmt(v, ".3f") for v in r["cmd"]), _fmt(r["state_age"], ".4f"),
     _fmt(r["odom_age"], ".4f"), _fmt(r["map_age"], ".3f"), _fmt(r["tick_ms"], ".3f"), _fmt(r["late_ms"], ".3f")]
    for r in records))
