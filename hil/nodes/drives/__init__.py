"""Drive profiles: the controller talks to the drive in the drive's protocol, the plant emulates it.

``base`` (the ``DriveLink`` the controller node talks through, its samples and events), ``profile``
(the scenario's ``[drive]`` table and the nodes it builds), one module per profile on the controller
side: ``flexlink`` (the plant's own sensor frames), ``odrive``, ``cia402``, the last two beside the
gauge node (``gauge_node``: GaugeFrame and its pairing with the drive's feedback); the protocols they
speak: ``cansimple`` (ODrive's frame layout), ``cia301`` (CANopen), ``cia402_states`` (the drive's
state machine); the plant side: ``emulated_odrive``, ``emulated_cia402``.
"""

__all__ = ["base", "cansimple", "cia301", "cia402", "cia402_states", "emulated_cia402", "emulated_odrive",
           "flexlink", "gauge_node", "odrive", "profile"]
