"""A drive beside a gauge node: drive samples and GaugeFrames paired by their trigger counter."""

from __future__ import annotations

import pytest

from hil.can.protocol import Decoder, Encoder
from hil.can.secoc import SecOcReceiver
from hil.nodes.drives import cansimple
from hil.nodes.drives.base import NOTHING, LinkStats, NodeContext, Sample
from hil.nodes.drives.gauge_node import DriveSample, GaugePairing, GaugeSample
from hil.nodes.drives.odrive import ODriveLink


def test_equal_counters_pair_in_either_order() -> None:
    pairing = GaugePairing(LinkStats())
    assert pairing.add_drive(DriveSample(10, 300)) is None
    assert pairing.add_gauge(GaugeSample((1, 2), 300 % 256)) == (DriveSample(10, 300), GaugeSample((1, 2), 44))
    assert pairing.add_gauge(GaugeSample((3, 4), 45)) is None
    assert pairing.add_drive(DriveSample(11, 301)) == (DriveSample(11, 301), GaugeSample((3, 4), 45))
    assert pairing.stats.unpaired_samples == 0


def test_the_older_half_of_a_mismatch_is_discarded_and_counted() -> None:
    pairing = GaugePairing(LinkStats())
    pairing.add_gauge(GaugeSample((1, 2), 5))
    assert pairing.add_drive(DriveSample(10, 6)) is None  # the gauge frame of trigger 5 is older
    assert pairing.gauge is None and pairing.drive == DriveSample(10, 6) and pairing.stats.unpaired_samples == 1
    assert pairing.add_gauge(GaugeSample((3, 4), 6)) == (DriveSample(10, 6), GaugeSample((3, 4), 6))
    pairing.add_drive(DriveSample(10, 255))
    assert pairing.add_gauge(GaugeSample((3, 4), 0)) is None  # wraps: the drive sample of 255 is older
    assert pairing.drive is None and pairing.stats.unpaired_samples == 2


def _odrive(gauge_count: int = 2) -> ODriveLink:
    link = ODriveLink(3, 4096)
    link.attach(NodeContext(0, Decoder(0, link.messages), SecOcReceiver(None), gauge_count, 0.008))
    return link


def test_a_drive_sample_and_its_gauge_frame_make_one_fresh_sample_of_the_controllers_gauges() -> None:
    link = _odrive(gauge_count=1)
    estimates = cansimple.encoder_estimates(3, 0.5, 0.0)
    assert link.on_frame(estimates, 0.0) == NOTHING
    gauge = Encoder(0).encode("GaugeFrame", {"sync_counter": 0, "strain_adc_0": -5, "strain_adc_1": 9})
    assert link.owns(gauge)
    event = link.on_frame(gauge, 0.0)
    assert event.sample == Sample(2048, (-5,), 0) and event.fresh and not event.untrusted


def test_more_than_two_gauges_are_refused() -> None:
    with pytest.raises(ValueError, match="gauge_count = 3"):
        _odrive(gauge_count=3)


def test_receive_filters_pass_the_gauge_frame_and_the_drives_ids() -> None:
    filters = _odrive().receive_filters()
    assert filters[0] == {"can_id": 0x6A0, "can_mask": 0x7FF, "extended": False}
    assert filters[1:] == ODriveLink(3, 4096).drive_filters()


def _gauge(encoder: Encoder, counter: int) -> object:
    return encoder.encode("GaugeFrame", {"sync_counter": counter % 256, "strain_adc_0": counter, "strain_adc_1": 0})


@pytest.mark.parametrize("first_counter", [0, 137, 255], ids=["from 0", "from 137", "from 255"])
def test_the_odrive_link_pairs_with_a_stream_that_began_before_it(first_counter) -> None:
    """An ODrive that streams from power-up and its gauge node count from there: the link's first estimates frame
    is trigger ``first_counter`` to the gauge node; every sample pairs, none is counted unpaired."""
    link, encoder = _odrive(gauge_count=1), Encoder(0)
    samples = []
    for k in range(300):
        assert link.on_frame(cansimple.encoder_estimates(3, k / 4096, 0.0), 0.0) == NOTHING
        event = link.on_frame(_gauge(encoder, first_counter + k), 0.0)
        samples.append(event.sample)
    assert link.stats.unpaired_samples == 0
    assert [s.encoder_counts for s in samples] == list(range(300))
    assert [s.strain_adc[0] for s in samples] == [first_counter + k for k in range(300)]
    assert [s.sample_counter % 256 for s in samples] == [(first_counter + k) % 256 for k in range(300)]


def test_a_gauge_frame_waiting_before_the_first_estimates_frame_is_an_older_triggers() -> None:
    link, encoder = _odrive(gauge_count=1), Encoder(0)
    link.on_frame(_gauge(encoder, 40), 0.0)  # the gauge frame of the trigger before the link heard its estimates
    link.on_frame(cansimple.encoder_estimates(3, 0.0, 0.0), 0.0)
    assert link.on_frame(_gauge(encoder, 41), 0.0).sample.strain_adc == (41,)
    assert link.stats.unpaired_samples == 0


def test_after_alignment_a_lost_gauge_frame_is_counted_unpaired() -> None:
    link, encoder = _odrive(gauge_count=1), Encoder(0)
    for k in range(3):
        link.on_frame(cansimple.encoder_estimates(3, 0.0, 0.0), 0.0)
        link.on_frame(_gauge(encoder, 90 + k), 0.0)
    link.on_frame(cansimple.encoder_estimates(3, 0.0, 0.0), 0.0)  # its gauge frame (93) lost
    link.on_frame(cansimple.encoder_estimates(3, 0.0, 0.0), 0.0)
    assert link.on_frame(_gauge(encoder, 94), 0.0).sample is not None
    assert link.stats.unpaired_samples == 1
