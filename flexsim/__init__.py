"""flexsim: physics of a single flexible link.

Assumed modes, state space, zeros, integrators, hub friction, sensors and actuator.
"""
