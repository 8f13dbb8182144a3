"""The rehearsal before a real-time run: the whole sample path on pieces of its own."""

from hil.core.plant import PlantConfig
from hil.core.settings import SimSettings, prepare
from hil.nodes.warm_up import REHEARSAL_SAMPLES, rehearse


def test_the_rehearsal_answers_every_sample_on_its_own_pieces_at_1_khz():
    settings = SimSettings(controller="fixed", duration_s=1.0, plant=PlantConfig(period_s=0.001))
    parts, untouched = prepare(settings), prepare(settings)
    assert rehearse(parts) == REHEARSAL_SAMPLES  # enabled, every sample answered in RUN
    assert parts.plant.periods == REHEARSAL_SAMPLES and parts.plant.time_s == REHEARSAL_SAMPLES * 0.001
    assert parts.controller.telemetry()["weight_crc32"] != untouched.controller.telemetry()["weight_crc32"]  # learned
    assert untouched.plant.periods == 0
