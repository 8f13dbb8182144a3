"""The image runner (firmware_model.cortex_m.image_runner) and the board (cortex_m.board) on a tiny test image.

``echo_image/echo.c`` follows the board contract (vector table, painted stack, .data copied from its
load address, wfi in ``hal_wait_for_interrupt``) without the controller, so the runner is tested
independently of the application image: frames echoed, the key page, the NVM page across a power
cycle, NOW_US, the drive board's encoder and ADC, the stack high-water mark against GCC's own
``-fstack-usage`` figures, the block-costed cycles against the profiler's per-instruction accounting
of the same trace, and the linker-map sizes against ``arm-none-eabi-size``.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

pytest.importorskip("unicorn", reason="unicorn not installed (pip install -e '.[test]')")
pytest.importorskip("capstone", reason="capstone not installed (pip install -e '.[test]')")
pytest.importorskip("elftools", reason="pyelftools not installed (pip install -e '.[test]')")

from firmware_model.cortex_m.image import arm_gcc_available  # noqa: E402

pytestmark = pytest.mark.skipif(
    not arm_gcc_available(),
    reason="arm-none-eabi-gcc not installed (CI: apt-get update && apt-get install -y gcc-arm-none-eabi)",
)

from firmware_model.cortex_m.board import (  # noqa: E402
    NVM_PAGE_BYTES,
    RX_FIFO_DEPTH,
    CanFrame,
    EmuCan,
    make_board,
)
from firmware_model.cortex_m.image_runner import (  # noqa: E402
    EXCEPTION_ENTRY_CYCLES,
    EXCEPTION_FRAME_BYTES,
    EXCEPTION_RETURN_CYCLES,
    ImageRunner,
)
from firmware_model.cortex_m.profile import Profile  # noqa: E402

KEY = bytes(range(0x10, 0x20))


@pytest.fixture
def echo(echo_image) -> dict[str, Path]:
    return echo_image


def _runner(echo: dict[str, Path], board: str = "hil", **kwargs) -> ImageRunner:
    return ImageRunner(echo["elf"], echo["ld"], board, **kwargs)


def _frame_usage(su: Path, function: str) -> int:
    """Bytes of ``function``'s frame from GCC's ``.su`` file (``file:line:col:name  bytes  static``)."""
    for line in su.read_text().splitlines():
        fields = line.split()
        if fields[0].endswith(f":{function}"):
            return int(fields[1])
    raise KeyError(function)


def test_boot_copies_data_from_its_load_address_and_waits_in_wfi(echo) -> None:
    runner = _runner(echo)
    sent = runner.boot()
    assert sent == (CanFrame(0x7FF, False, (7).to_bytes(4, "little")),)  # .data's initial 7, copied by Reset_Handler
    assert runner.machine.uc.reg_read(runner._arm.UC_ARM_REG_PC) == runner.wfi_address
    assert runner.machine.read(runner.wfi_address, 2) == b"\x30\xbf"
    assert runner.stats.boot_instructions > 100  # the stack paint loop ran


def test_frames_in_the_fifo_are_echoed_in_order(echo) -> None:
    runner = _runner(echo)
    runner.boot()
    runner.board.can.push(CanFrame(0x123, False, b"\x01\x02\x03"))
    runner.board.can.push(CanFrame(0x1ABCDE0, True, bytes(8)))
    record = runner.irq(0)
    assert record.sent == (CanFrame(0x124, False, b"\xfe\xfd\xfc"), CanFrame(0x1ABCDE1, True, b"\xff" * 8))
    assert not runner.board.can.rx
    assert record.irq == 0 and record.instructions > 0 and record.host_s > 0


def test_rx_fifo_overflow_drops_the_newest_and_counts_it() -> None:
    can = EmuCan()
    for k in range(RX_FIFO_DEPTH):
        assert can.push(CanFrame(k, False, b""))
    assert not can.push(CanFrame(999, False, b""))
    assert (can.read(0x00, 4), can.read(0x18, 4), can.read(0x04, 4)) == (RX_FIFO_DEPTH, 1, 0)
    with pytest.raises(ValueError, match="0..8"):
        EmuCan().push(CanFrame(1, False, bytes(9)))


def test_key_page_holds_the_provisioned_key_or_stays_erased(echo) -> None:
    for key, expected in ((KEY, KEY[:8]), (None, b"\xff" * 8)):
        runner = _runner(echo, key=key)
        runner.boot()
        runner.board.can.push(CanFrame(0x7F1, False, b""))
        assert runner.irq(0).sent == (CanFrame(0x7F9, False, expected),)
    with pytest.raises(ValueError, match="16"):
        _runner(echo, key=b"short")


def test_nvm_page_survives_a_power_cycle_and_counts_erases(echo, tmp_path) -> None:
    nvm_file = tmp_path / "nvm.bin"
    runner = _runner(echo, nvm_file=nvm_file)
    runner.boot()
    runner.board.can.push(CanFrame(0x7F0, False, bytes([2, 1, 0xAA, 0xBB, 1, 2, 3, 4])))  # erase, program slot 2
    runner.board.can.push(CanFrame(0x7F0, False, bytes([2, 0, 0x11, 0x11, 5, 6, 7, 8])))  # slot 2 again: refused
    runner.irq(0)
    nvm = runner.board.nvm
    assert (nvm.erases, nvm.programs, nvm.refused) == (1, 1, 1)
    runner.save_nvm()
    assert len(nvm_file.read_bytes()) == NVM_PAGE_BYTES
    again = _runner(echo, nvm_file=nvm_file)  # power cycle: a new runner with the same file
    page = again.board.nvm.page()
    assert page[16:24] == bytes([2, 1, 0xAA, 0xBB, 1, 2, 3, 4])
    assert page[:16] == b"\xff" * 16 and page[24:] == b"\xff" * (NVM_PAGE_BYTES - 24)


def test_nvm_refuses_writes_while_locked() -> None:
    board = make_board("hil")
    memory = bytearray(b"\xff" * NVM_PAGE_BYTES)
    board.nvm.attach(lambda addr, size: bytes(memory[addr - 0x0807F800:addr - 0x0807F800 + size]),
                     lambda addr, data: memory.__setitem__(slice(addr - 0x0807F800, addr - 0x0807F800 + len(data)), data))
    board.nvm.write(0x00, 4, 0x45670123)
    board.nvm.write(0x00, 4, 0x12345678)  # wrong second key: locked again
    board.nvm.write(0x04, 4, 1)
    assert (board.nvm.erases, board.nvm.refused, board.nvm.unlocked) == (0, 1, False)


def test_tick_reads_now_us(echo) -> None:
    runner = _runner(echo)
    runner.boot()
    runner.board.timebase.now_us = 2**32 + 12345  # the 32-bit counter wraps
    (frame,) = runner.irq(1).sent
    assert int.from_bytes(frame.data[:4], "little") == 12345


def test_drive_board_encoder_and_adc_registers(echo) -> None:
    runner = _runner(echo, "drive")
    runner.boot()
    runner.board.encoder.count = -5
    runner.board.adc.strain_adc = [-300, 1, 2, 3]
    runner.board.adc.ready = True
    (frame,) = runner.irq(2).sent
    assert int.from_bytes(frame.data[:4], "little", signed=True) == -5
    assert int.from_bytes(frame.data[4:6], "little", signed=True) == -300 and frame.data[6] == 1
    assert runner.board.adc.torque_q15 == -300
    with pytest.raises(ValueError, match="board"):
        make_board("bench")
    assert make_board("hil").encoder is None


def test_stack_high_water_mark_matches_gcc_frame_sizes(echo) -> None:
    """Each level of ``deep`` costs its frame (GCC's -fstack-usage figure): the painted-stack mark grows by it."""
    frame = _frame_usage(echo["su"], "deep")
    marks = []
    for depth in (4, 12):
        runner = _runner(echo)
        runner.boot()
        runner.board.can.push(CanFrame(0x7F2, False, bytes([depth])))
        runner.irq(0)
        marks.append(runner.stack_bytes())
    assert marks[1] - marks[0] == 8 * frame
    boot_only = _runner(echo)
    boot_only.boot()
    assert marks[0] > boot_only.stack_bytes() + EXCEPTION_FRAME_BYTES


def test_block_costs_equal_the_profilers_per_instruction_accounting(echo) -> None:
    """The per-block precomputed cost equals ``CortexM._account`` (instruction by instruction) on the same
    trace, the native (C) trace hook gives what the Python hook gives, and the instruction count equals a
    per-instruction hook's (``profile="insn"``)."""
    counts = {}
    for profile, native in (("block", True), ("block", False), ("insn", False)):
        runner = _runner(echo, profile=profile, native_trace=native)
        runner.boot()
        runner.board.can.push(CanFrame(0x7F2, False, bytes([6])))
        runner.board.can.push(CanFrame(0x55, False, b"\x01"))
        record = runner.irq(0)
        counts[profile, native] = record.instructions, record.cycles
        if profile == "block":
            reference = Profile("cortex-m4")
            runner.machine._account(reference, runner.last_trace(), runner.wfi_address)
            assert record.instructions == reference.instructions
            assert record.cycles == reference.cycles + EXCEPTION_ENTRY_CYCLES + EXCEPTION_RETURN_CYCLES
    assert counts["block", True] == counts["block", False]
    assert counts["block", True][0] == counts["insn", False][0] > 100


def test_image_sizes_agree_with_arm_none_eabi_size(echo) -> None:
    runner = _runner(echo)
    sizes = runner.sizes(echo["map"])
    out = subprocess.run(["arm-none-eabi-size", "-A", str(echo["elf"])], capture_output=True, text=True, check=True).stdout
    section = {m.group(1): int(m.group(2)) for m in re.finditer(r"^(\.\S+)\s+(\d+)\s+\d+", out, re.M)}
    assert sizes.flash_bytes == section[".isr_vector"] + section[".text"] + section.get(".data", 0)
    assert sizes.stack_reserved_bytes == 0x400
    assert sizes.ram_bytes == section.get(".data", 0) + section.get(".bss", 0) + 0x400


def test_bad_profile_and_unraised_handler_are_errors(echo) -> None:
    with pytest.raises(ValueError, match="profile"):
        _runner(echo, profile="fast")
    runner = _runner(echo)
    with pytest.raises(RuntimeError, match="boot"):
        runner.irq(0)
    runner.boot()
    assert not runner.has_handler(3)
    with pytest.raises(ValueError, match="irq 3"):
        runner.irq(3)
