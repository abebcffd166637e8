"""The JSON of a ``map serve`` run: maps published and their rate, latencies, stage times, what was received and
dropped, the guardrails' counts (:func:`map_server_summary`)."""

from __future__ import annotations

import numpy as np

from omnistair.deploy.report import perception_json, percentiles

INTERVAL_KEYS = ("n", "p50", "p99", "max")


def _drops(server, received: dict, perception: dict) -> dict:
  """Everything dropped on the way from the wire to a published map, by cause."""
  odo = server.odometry.stats
  return {"clouds_oversize": received.get("clouds_oversize", 0),
          "clouds_malformed": received.get("clouds_malformed", 0), "clouds_empty": received.get("clouds_empty", 0),
          "clouds_backlog": received.get("clouds_backlog_dropped", 0),
          "cloud_points_nonfinite": received.get("cloud_points_nonfinite", 0),
          "clouds_without_pose": perception.get("clouds_without_pose", 0),
          "clouds_replaced_before_fusion": perception.get("fusion_replaced", 0),
          "odometry_malformed": received.get("odometry_malformed", 0),
          "odometry_rejected": odo["dropped_nonfinite"] + odo["dropped_out_of_order"],
          "ticks_without_odometry": server.stats["ticks_without_odometry"],
          "ticks_odometry_stale": server.stats["ticks_odometry_stale"],
          "tick_errors": server.stats["tick_errors"], "publish_errors": server.stats["publish_errors"],
          "record_dropped": None if server.record_summary is None else server.record_summary["dropped"]}


def map_server_summary(server) -> dict:
  """The summary of a :class:`omnistair.dds.map_server.MapServer` (times from its start, ``server.t0``); what it
  holds so far before or during a run."""
  t0 = server.t0 or 0.0
  pub = np.asarray(server.published_t)
  span = float(pub[-1] - pub[0]) if pub.size > 1 else 0.0
  tm = server.times
  received = {} if server.inbox is None else dict(server.inbox.stats)
  perception = perception_json(server.perception, server.fusion_stats)
  lx, ly = server.view.length
  return {
    "maps": server.maps_mode, "recon_model": None if server.recon is None else str(server.recon.path),
    "dds": {"domain_id": server.dds.domain_id, "interface": server.dds.interface, "cloud": server.topics.cloud,
            "cloud_type": server.topics.cloud_type, "odom": server.topics.odom, **server.out.summary()},
    "grid": {"frame_id": server.frame_id, "length_x": lx, "length_y": ly, "resolution": server.view.resolution,
             "nx": server.view.nx, "ny": server.view.ny, "grid_map": server.codec is not None,
             "snapshot_radius": server.map_cfg.snapshot_radius},
    "seconds": server.cfg.seconds, "rate_hz_target": server.cfg.rate_hz, "ticks": server.stats["ticks"],
    "maps_published": server.stats["maps_published"],
    "first_map_s": None if not pub.size else float(pub[0] - t0),
    "message_bytes": {k: server.stats[k + "_bytes"] / pub.size if pub.size else None for k in ("grid_map", "points")},
    "rate_hz": (pub.size - 1) / span if span > 0 else None,
    "interval_ms": percentiles(np.diff(pub) * 1e3, INTERVAL_KEYS),
    "latency_ms": {k: percentiles(tm[k]) for k in ("cloud_arrival_to_map", "cloud_publication_to_map",
                                                   "extraction_to_publication", "odometry_age")},
    "stage_ms": {k: percentiles(tm[k]) for k in ("extraction", "egau", "view", "encode", "write", "tick")},
    "late_ms": percentiles(tm["late"]), "deadline_misses": server.stats["deadline_misses"],
    "drops": _drops(server, received, perception),
    "guardrails": dict(server.guardrails),
    "received": received or None, "perception": perception,
    "odometry_buffer": dict(server.odometry.stats),
    "record": server.record_summary,
    "last_error": server.last_error, "error": server.error,
  }
