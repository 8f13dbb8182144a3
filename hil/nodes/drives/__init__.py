"""Drive profiles: the controller talks to the drive in the drive's protocol, the plant emulates it.

``base`` (the ``DriveLink`` the controller node talks through, gauge pairing), ``cansimple``
(ODrive's frame layout), ``odrive`` (controller side), ``emulated_odrive`` (plant side).
"""
