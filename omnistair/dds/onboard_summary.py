"""The JSON of a ``deploy run``: ticks, modes and transitions, stage times, lateness, what was received and
written, the perception's counts (:func:`onboard_summary`)."""

from __future__ import annotations

from omnistair.deploy.report import perception_json, percentiles, transitions_json


def onboard_summary(loop) -> dict:
  """The summary of an :class:`omnistair.dds.onboard.OnboardLoop` (times from its start, ``loop.t0``); what it
  holds so far before or during a run."""
  ctl = loop.controller
  sup = ctl.supervisor
  recs = loop.records
  walking = [r for r in recs if r["walking"]]
  t0 = loop.t0 or 0.0
  return {
    "policy": str(loop.policy.path), "maps": loop.maps_mode,
    "dds": {"domain_id": loop.dds.domain_id, "interface": loop.dds.interface, **loop.topics.summary()},
    "seconds": loop.cfg.seconds, "ticks": len(recs), "policy_ticks": len(walking),
    "control_dt": loop.policy.spec.control_dt,
    "first_state_s": None if loop.first_state_t is None else loop.first_state_t - t0,
    "modes_reached": list(loop.modes_reached), "final_mode": sup.mode,
    "transitions": transitions_json(sup.transitions, t0),
    "faults": dict(sup.faults), "state_loss_to_damping": loop.state_loss,
    "stage_ms": {"extraction": percentiles([r["extract_ms"] for r in recs
                                            if r["map_age"] is not None or r["extract_ms"]]),
                 "egau": percentiles([r["egau_ms"] for r in recs if r["egau_ms"]]),
                 "policy": percentiles([r["policy_ms"] for r in walking]),
                 "tick": percentiles([r["tick_ms"] for r in recs])},
    "deadline_misses": int(ctl.stats["deadline_misses"]), "late_ms": percentiles([r["late_ms"] for r in recs]),
    "cloud_to_tick_ms": percentiles(loop.cloud_latency_ms),
    "command_writer": None if loop.writer is None else loop.writer.stats(),
    "received": None if loop.inbox is None else dict(loop.inbox.stats),
    "perception": perception_json(loop.perception, loop.fusion_stats),
    "odometry_buffer": dict(loop.odometry.stats), "controller": dict(ctl.stats),
    "other_lowcmd_publishers": loop.other_commanders, "error": loop.error,
  }
