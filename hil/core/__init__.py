"""What the bus side and the in-process side of a loop share.

The plant side of a loop (``plant``: beam, integrator, emulated sensors and actuator), building
and configuring a controller (``controllers``, ``configure``, ``baseline_design``), the settings
of a run (``settings``), reference profiles, the recorded ``trajectory`` and its unit
conversions, step metrics and the verdict (``metrics``), plots, progress and JSON values.
Imports no other room of ``hil``.
"""

__all__ = ["baseline_design", "configure", "controllers", "display", "errors", "forked", "full_state", "jsonvalue",
           "law_controller", "lqr", "metrics", "observer_lqr", "plant", "plots", "progress", "reference",
           "settings", "settings_file", "trajectory", "tuning_table", "typecheck"]
