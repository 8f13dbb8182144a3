"""flexsim: physics of a single flexible link (assumed modes, state space, zeros, integrators, hub friction, sensors, actuator)."""
