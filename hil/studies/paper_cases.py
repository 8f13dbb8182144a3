"""The paper's simulation experiments (Register, Book & Alford, section 3, Figs. 5-8) as cases.

Each ``PaperCase`` is one caption: beam length, plant damping, cost weights Q, R, S (with
C1B = C2B = 1), the learning rate tuned here, reference and duration, and what the paper says
happens.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from flexsim.params import BeamParams
from hil.core.plant import PlantConfig
from hil.core.settings import SimSettings

TORQUE_LIMIT_NM = 2.0
"""|torque| limit [N*m]: above Q e_max / R (1 N*m for the 0.5 rad step, Q = R = 1)."""

COMMON_CONTROLLER_SETTINGS = {
    "c1b": 1.0,
    "c2b": 1.0,
    "torque_limit_nm": TORQUE_LIMIT_NM,
    "velocity_scale_rad_s": 5.0,
    "init_weight_scale": 0.5,
    "velocity_estimator": "tustin",
    "cost": "paper",
}
"""Controller settings shared by every case (the paper: C1B = C2B = 1, plant unknown, Eq. 5
velocity, Eq. 4 cost)."""

SENSINGS = ("paper", "realistic")
"""How a case's plant is measured. "paper": the paper's assumption of ideal measurements — a hub encoder of
``PAPER_ENCODER_COUNTS_PER_REV`` (0.37 urad a count: unquantised for the Tustin estimator) and the noise-free
gauge; "realistic": this project's 14-bit hub encoder (``REALISTIC_ENCODER_COUNTS_PER_REV``, 0.38 mrad a count),
whose quantisation the Tustin estimator (pole at z = -1) turns into Nyquist-rate velocity noise. Both use the
paper's estimator (Tustin, Eq. 5) and cost (Eq. 4)."""
PAPER_ENCODER_COUNTS_PER_REV = 2**24
"""The "paper" sensing's encoder [counts per revolution]: the finest ``HubEncoder`` and ``ControllerConfig`` take."""
REALISTIC_ENCODER_COUNTS_PER_REV = 16384
"""The "realistic" sensing's 14-bit encoder [counts per revolution] (``PlantConfig``'s default)."""

LEARNING_RATE_GRID = (0.02, 0.05, 0.1, 0.2)
"""The bounded learning-rate sweep of ``tune_learning_rate``."""

TUNING_TAIL_S = 20.0
"""Tuning score: RMS tip error [rad] over the last this many seconds (one period of the 10-s-step square wave)."""


@dataclass(frozen=True)
class PaperCase:
    """One experiment of the paper (SI units).

    name: short id (``fig6``). figure: the paper's figure ("Fig. 6", or "" when none).
    length_m: beam length. modal_damping: damping ratio of every flexible mode [-].
    hub_friction_nms: viscous hub friction [N*m*s/rad]. q, r, s: cost weights of Eq. 4.
    learning_rate: tuned here (``tune_learning_rate``, recorded by hand in ``PAPER_CASES``), with realistic sensing.
    paper_sensing_learning_rate: the same sweep with the paper's sensing (None: ``learning_rate``) — the paper
    gives no learning rate, so each sensing gets the best of the same grid.
    paper_converges: what the paper reports. paper_claim: its words, briefly.
    reference: reference spec; None: ``hil.core.reference.default_reference`` for the length
    (10-s steps up to 1.4 m, 20-s beyond: the paper gives no period, a step must be long
    enough to settle). duration_s: learning run length [s].
    """

    name: str
    figure: str
    length_m: float
    modal_damping: float
    hub_friction_nms: float
    q: float
    r: float
    s: float
    learning_rate: float
    paper_converges: bool
    paper_claim: str
    reference: str | None = None
    duration_s: float = 100.0
    paper_sensing_learning_rate: float | None = None

    def learning_rate_for(self, sensing: str) -> float:
        """The tuned learning rate of this case with ``sensing``."""
        if sensing == "paper" and self.paper_sensing_learning_rate is not None:
            return self.paper_sensing_learning_rate
        return self.learning_rate

    def sim_settings(
        self,
        fidelity: str = "exact",
        controller: str = "float",
        velocity_weight: str = "s",
        learning_rate: float | None = None,
        duration_s: float | None = None,
        sensing: str = "realistic",
    ) -> SimSettings:
        """The ``SimSettings`` of this case (optionally another learning rate / duration), measured with ``sensing``
        (``SENSINGS``)."""
        if sensing not in SENSINGS:
            raise ValueError(f"sensing = {sensing!r} is not allowed; choose one of {', '.join(SENSINGS)}")
        beam = BeamParams(
            length_m=self.length_m, modal_damping=self.modal_damping, hub_friction_nms=self.hub_friction_nms
        )
        counts = PAPER_ENCODER_COUNTS_PER_REV if sensing == "paper" else REALISTIC_ENCODER_COUNTS_PER_REV
        plant = PlantConfig(beam=beam, fidelity=fidelity, torque_limit_nm=TORQUE_LIMIT_NM, encoder_counts_per_rev=counts)
        settings = COMMON_CONTROLLER_SETTINGS | {
            "q": self.q,
            "r": self.r,
            "s": self.s,
            "velocity_weight": velocity_weight,
            "learning_rate": self.learning_rate_for(sensing) if learning_rate is None else learning_rate,
        }
        return SimSettings(
            plant=plant,
            controller=controller,
            controller_settings=settings,
            reference=self.reference,
            duration_s=self.duration_s if duration_s is None else duration_s,
        )


FIG8_GAINS = {"q": 0.15, "r": 1.6, "s": 0.25}

FIG5_MODAL_DAMPING = 0.2
FIG5_HUB_FRICTION_NMS = 0.3
"""Plant damping of the Fig. 5 case (the paper gives none; see ``damping_study``)."""

PAPER_CASES: tuple[PaperCase, ...] = (
    PaperCase("fig5", "Fig. 5", 0.4, FIG5_MODAL_DAMPING, FIG5_HUB_FRICTION_NMS, 1.0, 1.0, 0.0, 0.02, True,
              "with plant damping, S = 0 (the method of [7]) converges", paper_sensing_learning_rate=0.05),
    PaperCase("fig5_undamped", "", 0.4, 0.0, 0.0, 1.0, 1.0, 0.0, 0.1, False,
              "no damping and S = 0: no Q, R, learning rate found that converges", paper_sensing_learning_rate=0.02),
    PaperCase("fig6", "Fig. 6", 0.4, 0.0, 0.0, 1.0, 1.0, 0.2, 0.1, True,
              "no damping, S = 0.2: the modified cost converges", paper_sensing_learning_rate=0.1),
    PaperCase("fig7", "Fig. 7", 0.8, 0.0, 0.0, 0.25, 1.0, 0.175, 0.05, True,
              "0.8 m, no damping: works relatively well", paper_sensing_learning_rate=0.02),
    PaperCase("fig8", "Fig. 8", 1.2, 0.0, 0.0, **FIG8_GAINS, learning_rate=0.1, paper_converges=True,
              paper_claim="1.2 m, no damping: works relatively well (up to about 1.2 m)", paper_sensing_learning_rate=0.05),
    PaperCase("long_1.4", "", 1.4, 0.0, 0.0, **FIG8_GAINS, learning_rate=0.02, paper_converges=False,
              paper_claim="beyond about 1.2 m ANN control fails", paper_sensing_learning_rate=0.05),
    PaperCase("long_1.6", "", 1.6, 0.0, 0.0, **FIG8_GAINS, learning_rate=0.1, paper_converges=False,
              paper_claim="beyond about 1.2 m ANN control fails", paper_sensing_learning_rate=0.05),
    PaperCase("long_2.0", "", 2.0, 0.0, 0.0, **FIG8_GAINS, learning_rate=0.1, paper_converges=False,
              paper_claim="beyond about 1.2 m ANN control fails", paper_sensing_learning_rate=0.02),
)


def case_by_name(name: str) -> PaperCase:
    """The case called ``name`` (``ValueError`` listing the names)."""
    for case in PAPER_CASES:
        if case.name == name:
            return case
    raise ValueError(f"paper case {name!r} is unknown; choose one of {', '.join(c.name for c in PAPER_CASES)}")


def with_damping(case: PaperCase, modal_damping: float, hub_friction_nms: float) -> PaperCase:
    """A copy of ``case`` on a plant with other damping."""
    return dataclasses.replace(case, modal_damping=modal_damping, hub_friction_nms=hub_friction_nms)


DAMPING_GRID = ((0.0, 0.0), (0.2, 0.0), (0.5, 0.0), (0.0, 0.1), (0.05, 0.3), (0.2, 0.3), (0.05, 1.0))
"""(modal damping ratio, hub friction [N*m*s/rad]) pairs of ``damping_study``."""
