"""The two HIL nodes and their pacing: ``plant_node``, ``controller_node``, ``timing``, ``realtime``;
``drives``: the drive profiles (one link per profile on the controller side, the emulations on the plant side).

Each node is a pure core (frames in, frames out, time passed in) plus one I/O loop. Uses
``hil.can`` and ``hil.core`` only.
"""

__all__ = ["controller_node", "drives", "plant_node", "realtime", "timing"]
