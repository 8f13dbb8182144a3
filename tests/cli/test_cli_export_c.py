"""``flexlink export-c --length-m``: the bundle is configured from the model and the tuned settings of that length."""

from flexsim.params import BeamParams
from hil.cli.export_c import _config_for_beam
from hil.core.configure import controller_config_for
from hil.core.plant import Plant, PlantConfig
from hil.core.tuning_table import tuned_entry


def test_length_gives_the_tuned_settings_and_the_models_gauge_gains():
    entry = tuned_entry(0.8)
    config, weights = _config_for_beam(BeamParams(length_m=0.8), "--length-m 0.8")
    plant = Plant(PlantConfig(beam=BeamParams(length_m=0.8), gauge_xi=entry.gauge_xi))
    assert config == controller_config_for(plant, **entry.controller_settings)
    assert config.tip_gain_rad_per_count[0] != 0.0 and weights == entry.weights_path
