"""The experiment over the bus is the in-process one: the same capture sample for sample (flexlink, ODrive),
the MCAP round trip keeps it, and the envelope's stop ends the torque."""

from dataclasses import replace

import numpy as np
import pytest

from flexsim.excitation import design_excitation
from flexsim.params import BeamParams
from hil.can.transport import resolve_bus_spec
from hil.core.plant import PlantConfig, plant_gauges
from hil.logs.mcap_log import RunLog
from hil.rig.identify import read_capture, run_in_process, run_over_bus, write_capture

BEAM = replace(BeamParams(), coulomb_friction_nm=0.04, static_friction_nm=0.05)
CONFIG = PlantConfig(beam=BEAM, realistic_sensors=True)


@pytest.mark.parametrize("drive", ["flexlink", "odrive"])
def test_over_the_uds_broker_equals_in_process(drive, tmp_path):
    plan = design_excitation(BeamParams(), 30.0)
    with RunLog(tmp_path / "identify.mcap") as log:
        bus = run_over_bus(CONFIG, plan, resolve_bus_spec("flexlink_uds", f"uds:{tmp_path / 'b.sock'}"), tmp_path, log,
                           drive=drive)
        write_capture(log, bus, plant_gauges(CONFIG)[0].counts_per_strain, CONFIG.gauge_xi, {})
    local = run_in_process(CONFIG, plan)
    assert len(bus.records) == len(local.records) == plan.samples
    assert bus.records == local.records
    capture, meta = read_capture(tmp_path / "identify.mcap")
    counts = np.array([r[0] for r in local.records])
    assert np.array_equal(capture.hub_angle_rad, (counts + 0.5) * 2 * np.pi / CONFIG.encoder_counts_per_rev)
    assert np.array_equal(capture.strain_counts[:, 0], [r[1][0] for r in local.records])
    assert capture.samples == plan.samples and meta["trip_reason"] == ""


def test_envelope_stop_zeroes_the_torque_and_shortens_the_capture():
    """A guess ten times the rig's hub inertia: the rig moves faster than the design expects."""
    plan = design_excitation(replace(BeamParams(), hub_inertia_kgm2=0.1), 30.0, rate_limit_rad_s=0.3)
    controller = run_in_process(CONFIG, plan)
    tripped = controller.commander.guard.tripped_at
    assert tripped is not None and "hub rate" in controller.tripped
    assert all(torque == 0.0 for _, _, torque in controller.records[tripped:])
    assert any(torque != 0.0 for _, _, torque in controller.records[:tripped])


def test_the_twin_at_the_rigs_true_values_is_the_rig_without_the_gauge_errors():
    """``replica_of``: the twin experiment with the rig's own beam and torque constant gives the rig's capture — the
    hub angle sample for sample (the gauges do not feed the commander), the strain within the gauge's noise once the
    rig's gain and offset are applied to the twin's ideal-gauge codes (13 counts rms input noise, the ADC rounding)."""
    from hil.rig.identify import replica_of

    config = replace(CONFIG, torque_constant_scale=0.95, gauge_gain_scale=1.1, gauge_offset_drift_counts_s=0.05)
    plan = design_excitation(BeamParams(), 30.0)
    rig = run_in_process(config, plan)
    twin = replica_of(config)(config.beam, 0.95, plan, 1500)
    counts = np.array([r[0] for r in rig.records[:1500]])
    assert twin.samples == 1500 and len(twin.torque_nm) == 1500
    assert np.array_equal(twin.hub_angle_rad, (counts + 0.5) * 2 * np.pi / config.encoder_counts_per_rev)
    gauge = plant_gauges(config)[0]
    time_s = np.arange(1500) * plan.period_s
    expected = 1.1 * twin.strain_counts[:, 0] + gauge.offset_counts + 0.05 * time_s
    error = np.array([r[1][0] for r in rig.records[:1500]]) - expected
    noise_counts = gauge.noise_std_v * gauge.amplifier_gain * 1.1 / gauge.lsb_v
    assert np.std(twin.strain_counts[:, 0]) > 50 * noise_counts  # the strain moves far more than the noise
    assert abs(np.mean(error)) < 1.0 and np.std(error) == pytest.approx(noise_counts, rel=0.1)
