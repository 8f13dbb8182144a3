"""The flexlink profile's link: SensorFrame/SensorStrain pairing, E2E conflicts, fault flags, SecOC, resync."""

from __future__ import annotations

import pytest

from hil.can.protocol import Decoder, Encoder, frame_id
from hil.can.secoc import Key, SecOcReceiver, SecOcSender
from hil.nodes.drives.base import FRESH, NOTHING, UNTRUSTED, NodeContext, Sample
from hil.nodes.drives.flexlink import FlexlinkLink

KEY = Key(bytes(range(16)))
PERIOD_S = 0.008


class _Plant:
    """The plant's side of the sensor frames: one encoder, one SecOC sender."""

    def __init__(self, gauge_count: int = 1) -> None:
        self.encoder, self.secoc, self.gauge_count = Encoder(0), SecOcSender(KEY), gauge_count

    def sample(self, k: int, encoder_counts: int = 100, strain: tuple[int, ...] = (7, 8, 9), **flags: int) -> list:
        frames = [self.encoder.encode("SensorFrame", {"encoder_counts": encoder_counts, "strain_adc_0": strain[0], **flags},
                                      counter=k % 16)]
        if self.gauge_count > 1:
            extra = {f"strain_adc_{i}": strain[i] for i in range(1, self.gauge_count)}
            frames.append(self.encoder.encode("SensorStrain", extra, counter=k % 16))
        return frames

    def auth(self, frames: list, k: int):
        return self.secoc.authenticate("SensorFrame", frames, fv=k)


def _link(gauge_count: int = 1) -> tuple[FlexlinkLink, Decoder]:
    link = FlexlinkLink()
    decoder = Decoder(0, ("SecOcAuth", *link.messages))
    link.attach(NodeContext(0, decoder, SecOcReceiver(KEY), gauge_count, PERIOD_S))
    return link, decoder


def test_one_gauge_steps_on_the_sensor_frame_and_rebuilds_the_sample_counter() -> None:
    link, _ = _link()
    plant = _Plant()
    events = [link.on_frame(plant.sample(k, encoder_counts=k)[0], 0.0) for k in range(20)]
    assert [e.sample for e in events] == [Sample(k, (7,), k) for k in range(20)]
    assert not any(e.fresh or e.untrusted for e in events)


def test_two_gauges_pair_sensor_frame_and_strain_by_counter() -> None:
    link, _ = _link(gauge_count=3)
    plant = _Plant(gauge_count=3)
    sensor, strain = plant.sample(0)
    assert link.on_frame(sensor, 0.0) == NOTHING
    assert link.on_frame(strain, 0.0).sample == Sample(100, (7, 8, 9), 0)
    sensor, strain = plant.sample(1)
    assert link.on_frame(strain, 0.0) == NOTHING  # no SensorFrame of its counter
    assert link.stats.incomplete_samples == 1
    link.on_frame(sensor, 0.0)
    link.on_frame(plant.sample(2)[0], 0.0)  # the SensorFrame of sample 1 never got its strain
    assert link.stats.incomplete_samples == 2


def test_an_authenticated_sample_is_fresh_a_forged_authenticator_untrusted() -> None:
    link, decoder = _link()
    plant = _Plant()
    frames = plant.sample(0)
    link.on_frame(frames[0], 0.0)
    assert link.on_auth(decoder.decode(plant.auth(frames, 0)), 0.0) == FRESH
    frames = plant.sample(1)
    link.on_frame(frames[0], 0.0)
    forged = SecOcSender(Key(bytes(16))).authenticate("SensorFrame", frames, fv=1)
    assert link.on_auth(decoder.decode(forged), 0.0) == UNTRUSTED
    assert link.stats.sensor_auth_failures == 1


def test_a_flagged_sample_is_not_stepped_and_its_authenticator_not_fresh() -> None:
    link, decoder = _link()
    plant = _Plant()
    frames = plant.sample(0, encoder_fault=1)
    assert link.on_frame(frames[0], 0.0) == NOTHING and link.stats.sensor_faults == 1
    assert link.on_auth(decoder.decode(plant.auth(frames, 0)), 0.0) == NOTHING


def test_a_second_sender_on_the_sensor_id_is_untrusted() -> None:
    link, _ = _link()
    plant = _Plant()
    link.on_frame(plant.sample(0)[0], 0.0)
    assert link.on_frame(plant.sample(0, encoder_counts=999)[0], 0.0) == UNTRUSTED
    assert link.stats.sensor_conflicts == 1


def test_reset_resyncs_the_sample_counter_from_the_next_plant_heartbeat() -> None:
    link, _ = _link()
    plant = _Plant()
    link.reset()
    uptime_ms = round(1234 * PERIOD_S * 1e3)
    link.on_frame(plant.encoder.encode("HeartbeatPlant", {"uptime_ms": uptime_ms, "node_state": 2}), 0.0)
    assert link.heard and link.stats.resyncs == 1 and not link.resync_pending
    assert link.on_frame(plant.sample(1235)[0], 0.0).sample.sample_counter == 1235


@pytest.mark.parametrize(("gauge_count", "names"), [(1, ("SensorFrame", "HeartbeatPlant")),
                                                    (2, ("SensorFrame", "SensorStrain", "HeartbeatPlant"))])
def test_receive_filters_pass_sensor_strain_only_with_more_than_one_gauge(gauge_count: int, names: tuple) -> None:
    link, _ = _link(gauge_count)
    assert [f["can_id"] for f in link.receive_filters()] == [frame_id(name) for name in names]


def test_the_link_sends_no_drive_frames_and_reports_no_drive_fault() -> None:
    link, _ = _link()
    assert link.enable_frames(0.0) == link.disable_frames(0.0) == link.torque_frames(1.0, 0.0) == link.poll(0.0) == []
    assert link.fault is None and link.poll_due_s() is None and not link.heard
