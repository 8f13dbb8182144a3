"""``flexlink deploy check``: the pre-flight checklist of a drive before a deploy run. It listens,
asks the drive what it can without changing its state, and never enables torque.

One module per drive profile (``odrive``, ``cia402``), each with one table of rows: a row names a
checklist line, what of the drive it judges (a CANSimple command, CiA objects) and its check and
detail; the table drives both what the check listens for or reads and the lines it reports.
``checklist`` holds what both share: the line type ``CheckItem``, the heartbeat bound, the nodes
besides the drive (the gauge node, another controller on the arm's ids) and the printed form.
"""

__all__ = ["checklist", "cia402", "odrive"]
