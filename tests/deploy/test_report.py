"""The run reports' shared pieces, worked by hand: percentile summaries, transitions, perception counts, timelines."""

from types import SimpleNamespace

import numpy as np
import pytest

from omnistair.deploy.report import (SIM_TIMELINE_COLUMNS, WIRE_TIMELINE_COLUMNS, perception_json, percentiles,
                                     transitions_json, write_sim_timeline, write_wire_timeline)


def test_percentiles_of_four_values():
  # sorted 1 2 3 4: p50 halfway between 2 and 3; p99 at index 0.99 * 3 = 2.97, i.e. 3 + 0.97 * (4 - 3)
  s = percentiles([4.0, 1.0, 3.0, 2.0])
  assert list(s) == ["n", "mean", "p50", "p99", "max"]
  assert s["n"] == 4 and s["mean"] == 2.5 and s["p50"] == 2.5 and s["max"] == 4.0
  assert s["p99"] == pytest.approx(3.97)


def test_percentiles_of_nothing_are_none_but_the_count():
  assert percentiles([]) == {"n": 0, "mean": None, "p50": None, "p99": None, "max": None}
  assert percentiles(np.zeros(0), ("p50", "max")) == {"p50": None, "max": None}


def test_percentiles_scaled_and_named():
  # periods of 2 ms and 4 ms given in seconds
  s = percentiles(np.array([0.002, 0.004]), ("n", "p50", "max", "mean"), scale=1e3, suffix="_ms")
  assert s == pytest.approx({"n": 2, "p50_ms": 3.0, "max_ms": 4.0, "mean_ms": 3.0})
  assert percentiles([1.0, 5.0, 2.0], ("median", "max"), prefix="fusion_ms_") == {"fusion_ms_median": 2.0,
                                                                                  "fusion_ms_max": 5.0}


def test_transitions_from_a_start_time():
  tr = [SimpleNamespace(t=10.5, src="wait", dst="damping", cause="first state")]
  assert transitions_json(tr, 10.0) == [{"t": 0.5, "from": "wait", "to": "damping", "cause": "first state"}]
  assert transitions_json(tr)[0]["t"] == 10.5


def test_perception_counts_keep_the_maps_listed_counters_and_prefix_the_fusions():
  p = SimpleNamespace(stats={"clouds": 3}, map=SimpleNamespace(stats={"fused_frames": 2, "cells": 99}))
  assert perception_json(p) == {"clouds": 3, "fused_frames": 2}
  assert perception_json(p, {"queued": 1}) == {"clouds": 3, "fused_frames": 2, "fusion_queued": 1}


def test_timelines(tmp_path):
  rec = {"t": 0.02, "mode": "hold", "cmd": [0.5, 0.0, -0.1], "state_age": 0.001, "odom_age": None, "map_age": None,
         "tick_ms": 1.23456, "late_ms": 0.0}
  write_wire_timeline(tmp_path / "wire.csv", [rec])
  rows = (tmp_path / "wire.csv").read_text().splitlines()
  assert rows == [",".join(WIRE_TIMELINE_COLUMNS), "0.0200,hold,0.500,0.000,-0.100,0.0010,,,1.235,0.000"]
  tick = SimpleNamespace(t=0.04, mode="policy", velocity_command=np.array([0.5, 0.0, 0.0]),
                         policy_map=SimpleNamespace(age=0.05), extract_ms=0.1, recon_ms=2.0, policy_ms=0.3,
                         total_ms=2.5, deadline_miss=False)
  write_sim_timeline(tmp_path / "sim.csv", [tick], [np.array([1.0, 2.0, 0.75, 0.1])])
  rows = (tmp_path / "sim.csv").read_text().splitlines()
  assert rows == [",".join(SIM_TIMELINE_COLUMNS),
                  "0.040,policy,1.0000,2.0000,0.7500,0.1000,0.500,0.000,0.000,0.050,0.100,2.000,0.300,2.500,0"]
