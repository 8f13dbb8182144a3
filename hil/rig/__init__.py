"""The HIL rig: the orchestrator (``run``), its host and tap, scenarios (``scenarios/*.toml``), pass criteria.

Uses ``hil.can``, ``hil.core``, ``hil.nodes`` and ``hil.logs``.
"""

__all__ = ["criteria", "host", "run", "scenario", "summary", "tap"]
