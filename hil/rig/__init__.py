"""The HIL rig: the orchestrator (``run``), its host and tap, scenarios (``scenarios/*.toml``), pass criteria,
the planned bus load (``busload``), a rogue sender for load tests (``rogue``), and test suites of scenarios
(``suite``) on rigs of their own (``rigs``) with their JUnit XML (``junit``) and HTML report (``html_report``).

Uses ``hil.can``, ``hil.core``, ``hil.nodes`` and ``hil.logs``.
"""

__all__ = ["busload", "calibrate", "criteria", "deploy", "host", "html_report", "identify",
           "identify_report", "junit", "live", "live_server", "preflight", "pytest_plugin", "rigs", "rogue",
           "run", "scenario", "suite", "summary", "tap"]
