"""The two HIL nodes and their pacing: ``plant_node``, ``controller_node`` (or ``pil_node``, the firmware image
in the emulator), ``timing``, ``realtime``, ``warm_up`` (the rehearsal before a real-time run).

Each node is a pure core (frames in, frames out, time passed in) plus one I/O loop. Uses
``hil.can`` and ``hil.core`` only.
"""

__all__ = ["controller_node", "drives", "fuzz", "pil_node", "plant_node", "realtime", "safe_stop", "step_log", "timing",
           "warm_up"]
