"""The on-drive board image (``make image BOARD=drive``) in the emulator, with modelled encoder-timer and ADC
registers (``cortex_m.board.Encoder`` / ``Adc``): every 8 ms control-timer interrupt reads them, steps, writes
the torque setpoint to the current loop (ADC TORQUE_Q15) and sends the TorqueCommand for the host; sample by
sample the torque equals ``FixedController``'s on the same measurements. A stale conversion (READY = 0) is not
stepped on.
"""

from __future__ import annotations

import math

import pytest

pytest.importorskip("unicorn", reason="unicorn not installed (pip install -e '.[test]')")

from firmware_model.config import ControllerConfig  # noqa: E402
from firmware_model.cortex_m.board import CanFrame  # noqa: E402
from firmware_model.cortex_m.image_runner import (  # noqa: E402
    IRQ_CAN_RX,
    IRQ_CONTROL_TIMER,
    ImageRunner,
    build_image,
    image_target_available,
)
from firmware_model.fixed_controller import FixedController  # noqa: E402
from firmware_model.interface import Measurement  # noqa: E402
from hil.can.contract import ModeCode  # noqa: E402
from hil.can.protocol import DBC_PATH, Decoder, Encoder, frame_id  # noqa: E402
from hil.can.secoc import Key, SecOcSender  # noqa: E402

pytestmark = pytest.mark.skipif(not image_target_available(),
                                reason="no `make image` in firmware_model/c (the C application image)")

RAW_KEY = bytes(range(16))
PERIOD_US = 8000
CONFIGS = {"one gauge": ControllerConfig(),
           "two gauges": ControllerConfig(tip_gain_rad_per_count=(2e-5, -1e-5), strain_offset_counts=(12, -7))}


@pytest.fixture(params=list(CONFIGS), scope="module")
def drive(request, tmp_path_factory):
    config = CONFIGS[request.param]
    files = build_image(config, DBC_PATH, "drive", hw_crc=False, build_root=tmp_path_factory.mktemp("drive"))
    return config, files


def _enabled(files) -> ImageRunner:
    runner = ImageRunner(files.elf, files.linker_script, "drive", key=RAW_KEY, hw_crc=True)
    runner.boot()
    host, secoc = Encoder(0), SecOcSender(Key(RAW_KEY))
    for frame in secoc.secure("ModeCommand", host.encode("ModeCommand", {"command": int(ModeCode.ENABLE)})):
        runner.board.can.push(CanFrame(frame.arbitration_id, False, bytes(frame.data)))
        runner.irq(IRQ_CAN_RX)
    return runner


def test_control_timer_steps_the_fixed_controller_on_the_encoder_and_adc_registers(drive) -> None:
    config, files = drive
    runner = _enabled(files)
    reference = FixedController(config)
    reference.enable()
    decoder = Decoder(0, ("TorqueCommand",))
    board, cycles = runner.board, []
    for k in range(200):
        encoder = round(600 * math.sin(0.03 * k))
        strain = [round(700 * math.cos(0.05 * k + g)) for g in range(config.gauge_count)]
        board.encoder.count = encoder
        board.adc.strain_adc = strain + [0] * (4 - len(strain))
        board.adc.ready = True
        board.timebase.now_us = (k + 1) * PERIOD_US
        record = runner.irq(IRQ_CONTROL_TIMER)
        command = reference.step(Measurement(encoder_counts=encoder, strain_adc=tuple(strain), setpoint_counts=0))
        torque = [decoder.decode(_message(f)) for f in record.sent if f.can_id == frame_id("TorqueCommand")]
        assert board.adc.torque_q15 == command.torque_q15, f"period {k}"
        assert [(t.signals["torque_q15"], t.signals["sample_counter"]) for t in torque] == [(command.torque_q15, k)]
        cycles.append(record.cycles)
    assert all(c > 0 for c in cycles) and runner.stack_bytes() > 0
    board.adc.ready = False  # the conversion did not complete: no step on stale readings
    board.timebase.now_us = 201 * PERIOD_US
    record = runner.irq(IRQ_CONTROL_TIMER)
    assert not [f for f in record.sent if f.can_id == frame_id("TorqueCommand")]


def _message(frame: CanFrame):
    import can

    return can.Message(arbitration_id=frame.can_id, is_extended_id=frame.extended, data=frame.data)
