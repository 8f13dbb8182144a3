"""The HIL rig: the orchestrator (``run``), its host and tap, scenarios (``scenarios/*.toml``), pass criteria,
the planned bus load (``busload``) and a rogue sender for load tests (``rogue``).

Uses ``hil.can``, ``hil.core``, ``hil.nodes`` and ``hil.logs``.
"""

__all__ = ["busload", "criteria", "deploy", "host", "live", "preflight", "rogue", "run", "scenario",
           "summary", "tap"]
