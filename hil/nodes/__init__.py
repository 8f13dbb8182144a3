"""The two HIL nodes and their pacing: ``plant_node``, ``controller_node``, ``timing``, ``realtime``.

Each node is a pure core (frames in, frames out, time passed in) plus one I/O loop. Uses
``hil.can`` and ``hil.core`` only.
"""

__all__ = ["controller_node", "drives", "fuzz", "plant_node", "realtime", "safe_stop", "step_log", "timing"]
