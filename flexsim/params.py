"""Physical parameters of the single flexible link (SI units), validated on construction.

Defaults are the paper's "generic manipulator" (section 2.3). The beam bends in the plane of
rotation about its thin side: ``width_m`` is the thickness in the bending direction, so the
second moment of area is ``I = height_m * width_m**3 / 12``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from flexsim.validate import check_range

MAX_MODES = 8
MAX_GEAR_RATIO = 1000.0


@dataclass(frozen=True)
class BeamParams:
    """Hub, beam and tip-mass parameters.

    hub_inertia_kgm2: hub inertia [kg m^2] (a direct-drive rotor included; a geared rotor goes in
        ``rotor_inertia_kgm2``).
    density_kgm3: beam density rho [kg/m^3].
    width_m: beam thickness in the bending direction w [m].
    height_m: beam height (stiff direction) h [m].
    tip_mass_kg: point mass at the free end m_l [kg].
    youngs_modulus_pa: Young's modulus E [Pa].
    length_m: beam length L [m].
    n_modes: number of assumed flexible modes (1..8).
    modal_damping: damping ratio per flexible mode [-]; a scalar applies to every mode,
        a tuple must have ``n_modes`` entries.
    hub_friction_nms: viscous hub friction b [N m s/rad] (torque -b * hub rate).
    coulomb_friction_nm: Coulomb (sliding) hub friction Tc [N m] (0: none).
    static_friction_nm: static (breakaway) hub friction Ts [N m], Tc <= Ts; the friction torque
        while slipping is -sign(w) * (Tc + (Ts - Tc) * exp(-(w / ws)**2)) (``flexsim.friction``).
    stribeck_velocity_rad_s: Stribeck velocity ws [rad/s] of the hub rate w.
    gear_ratio: motor revolutions per hub revolution N (>= 1): the hub receives N times the
        drive's torque.
    rotor_inertia_kgm2: motor rotor inertia about the motor shaft J_r [kg m^2]; it reaches the
        hub as N**2 * J_r, added to ``hub_inertia_kgm2`` (which excludes the rotor) in
        ``total_hub_inertia_kgm2``.

    All friction values are hub-side: friction in the motor or gearbox enters multiplied by N.
    """

    hub_inertia_kgm2: float = 0.01
    density_kgm3: float = 2700.0
    width_m: float = 0.001
    height_m: float = 0.02
    tip_mass_kg: float = 0.05
    youngs_modulus_pa: float = 71.0e9
    length_m: float = 0.4
    n_modes: int = 2
    modal_damping: float | tuple[float, ...] = 0.0
    hub_friction_nms: float = 0.0
    coulomb_friction_nm: float = 0.0
    static_friction_nm: float = 0.0
    stribeck_velocity_rad_s: float = 0.01
    gear_ratio: float = 1.0
    rotor_inertia_kgm2: float = 0.0

    def __post_init__(self) -> None:
        check_range("BeamParams", "hub_inertia_kgm2", self.hub_inertia_kgm2, 1e-6, 1e3)
        check_range("BeamParams", "density_kgm3", self.density_kgm3, 1.0, 1e5)
        check_range("BeamParams", "width_m", self.width_m, 1e-5, 0.1)
        check_range("BeamParams", "height_m", self.height_m, 1e-4, 1.0)
        check_range("BeamParams", "tip_mass_kg", self.tip_mass_kg, 0.0, 10.0)
        check_range("BeamParams", "youngs_modulus_pa", self.youngs_modulus_pa, 1e6, 1e12)
        check_range("BeamParams", "length_m", self.length_m, 0.05, 10.0)
        if isinstance(self.n_modes, bool) or not isinstance(self.n_modes, int):
            raise ValueError(f"BeamParams.n_modes = {self.n_modes!r} is not an integer; allowed 1 <= n_modes <= {MAX_MODES}")
        check_range("BeamParams", "n_modes", self.n_modes, 1, MAX_MODES)
        if isinstance(self.modal_damping, tuple):
            if len(self.modal_damping) != self.n_modes:
                raise ValueError(
                    f"BeamParams.modal_damping has {len(self.modal_damping)} entries; "
                    f"must be a scalar or have n_modes = {self.n_modes} entries"
                )
            for ratio in self.modal_damping:
                check_range("BeamParams", "modal_damping[i]", ratio, 0.0, 1.0)
        else:
            check_range("BeamParams", "modal_damping", self.modal_damping, 0.0, 1.0)
        check_range("BeamParams", "hub_friction_nms", self.hub_friction_nms, 0.0, 1e3)
        check_range("BeamParams", "coulomb_friction_nm", self.coulomb_friction_nm, 0.0, 1e3)
        check_range("BeamParams", "static_friction_nm", self.static_friction_nm, float(self.coulomb_friction_nm), 1e3)
        check_range("BeamParams", "stribeck_velocity_rad_s", self.stribeck_velocity_rad_s, 1e-6, 1e3)
        check_range("BeamParams", "gear_ratio", self.gear_ratio, 1.0, MAX_GEAR_RATIO)
        check_range("BeamParams", "rotor_inertia_kgm2", self.rotor_inertia_kgm2, 0.0, 1e3)

    def with_length(self, length_m: float) -> BeamParams:
        """A copy with another beam length [m]."""
        return replace(self, length_m=length_m)

    def with_modes(self, n_modes: int) -> BeamParams:
        """A copy with another number of flexible modes (a per-mode damping tuple is not carried over)."""
        damping = self.modal_damping if not isinstance(self.modal_damping, tuple) else 0.0
        return replace(self, n_modes=n_modes, modal_damping=damping)

    def undamped(self) -> BeamParams:
        """A copy without modal damping and hub friction (the paper's conservative model)."""
        return replace(self, modal_damping=0.0, hub_friction_nms=0.0, coulomb_friction_nm=0.0, static_friction_nm=0.0)

    @property
    def has_dry_friction(self) -> bool:
        """True when Coulomb or static hub friction is set (the plant then needs ``flexsim.friction``)."""
        return self.coulomb_friction_nm > 0.0 or self.static_friction_nm > 0.0

    @property
    def total_hub_inertia_kgm2(self) -> float:
        """Hub inertia with the reflected rotor, J0 + N**2 * J_r [kg m^2]: the J0 of the model."""
        return self.hub_inertia_kgm2 + self.gear_ratio**2 * self.rotor_inertia_kgm2

    @property
    def damping_ratios(self) -> tuple[float, ...]:
        """Damping ratio of each flexible mode [-], ``n_modes`` entries."""
        if isinstance(self.modal_damping, tuple):
            return tuple(float(r) for r in self.modal_damping)
        return (float(self.modal_damping),) * self.n_modes

    @property
    def area_m2(self) -> float:
        """Cross-section area w*h [m^2]."""
        return self.width_m * self.height_m

    @property
    def second_moment_m4(self) -> float:
        """Second moment of area for bending in the plane of rotation, h*w^3/12 [m^4]."""
        return self.height_m * self.width_m**3 / 12.0

    @property
    def flexural_rigidity_nm2(self) -> float:
        """Bending stiffness EI [N m^2]."""
        return self.youngs_modulus_pa * self.second_moment_m4

    @property
    def mass_per_length_kgm(self) -> float:
        """Mass per unit length rho*A [kg/m]."""
        return self.density_kgm3 * self.area_m2

    @property
    def beam_mass_kg(self) -> float:
        """Beam mass rho*A*L [kg]."""
        return self.mass_per_length_kgm * self.length_m

    @property
    def rigid_inertia_kgm2(self) -> float:
        """Inertia of the undeformed arm about the hub, J0 + rho*A*L^3/3 + m_l*L^2 [kg m^2] (J0 with the rotor)."""
        beam_kgm2 = self.mass_per_length_kgm * self.length_m**3 / 3.0
        return self.total_hub_inertia_kgm2 + beam_kgm2 + self.tip_mass_kg * self.length_m**2

    @property
    def hub_inertia_ratio(self) -> float:
        """Dimensionless hub inertia J0 / (rho*A*L^3) [-] (J0 with the rotor)."""
        return self.total_hub_inertia_kgm2 / (self.mass_per_length_kgm * self.length_m**3)

    @property
    def tip_mass_ratio(self) -> float:
        """Dimensionless tip mass m_l / (rho*A*L) [-]."""
        return self.tip_mass_kg / self.beam_mass_kg

    @property
    def frequency_scale_rad_s(self) -> float:
        """sqrt(EI / (rho*A*L^4)) [rad/s]: omega_n = beta_n^2 times this."""
        return math.sqrt(self.flexural_rigidity_nm2 / (self.mass_per_length_kgm * self.length_m**4))
