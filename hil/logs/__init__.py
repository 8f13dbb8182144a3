"""Run logs: MCAP writing and reading (``mcap_log``, ``sim_log``), the report, replay.

Uses ``hil.can``, ``hil.core`` and ``hil.nodes`` (replay re-runs recorded frames through the
controller node's core).
"""

__all__ = ["block_log", "capture", "deploy_config", "deploy_report", "digest", "drive_log", "mcap_log", "replay", "report",
           "schemas", "sensor_stream", "sim_log"]
