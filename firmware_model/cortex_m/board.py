"""The emulated flexlink-M4 board's peripherals (``firmware_model/c/board/emu_board.h``, ``/work/EMU_BOARD.md``).

Each class is a ``memory_map.Peripheral`` (registers at byte offsets from ``base``, 32-bit, little
endian) that the image runner maps as MMIO:

- ``EmuCan``: classic CAN 2.0; a 32-deep RX FIFO the runner fills (``push``; overflow drops the newest
  frame and counts it), TX frames collected as ``CanFrame`` s (``take_tx``) the runner puts on the bus;
- ``Timebase``: NOW_US, 32-bit microseconds from a clock the runner sets (``now_us``);
- ``NvmController``: the last 2 KiB flash page, erased and programmed a double-word at a time through
  the unlock sequence; the page lives in the emulated flash (``attach`` gives the controller the
  memory), erases are counted (wear) and the page is persisted to a file (``load`` / ``save``);
- ``Encoder`` and ``Adc`` (on-drive board only): the hub encoder count, four strain ADC readings with a
  READY flag, and the torque setpoint the image writes for the current loop (``torque_q15``).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

CAN_BASE = 0x4000_6400
TIMEBASE_BASE = 0x4000_0000
NVM_CTRL_BASE = 0x4002_2000
NVM_PAGE = 0x0807_F800
NVM_PAGE_BYTES = 0x800
NVM_KEYS = (0x4567_0123, 0xCDEF_89AB)
KEY_PAGE = 0x0807_F000
KEY_BYTES = 16
ENCODER_BASE = 0x4001_2C00
ADC_BASE = 0x5000_0000
ADC_CHANNELS = 4
RX_FIFO_DEPTH = 32
TX_MAILBOXES = 3
EXTENDED_ID = 0x8000_0000
PERIPHERAL_BYTES = 0x400
"""Address space of each peripheral (unicorn's ARM page is 1 KiB; every base is 1 KiB aligned)."""

_MASK32 = 0xFFFF_FFFF


@dataclass(frozen=True)
class CanFrame:
    """One classic CAN frame: 11- or 29-bit ``can_id``, 0..8 ``data`` bytes."""

    can_id: int
    extended: bool
    data: bytes


class _Registers:
    """Shared Peripheral defaults: a 1 KiB range that never stalls the bus."""

    size = PERIPHERAL_BYTES
    wait_function = ""

    def take_wait_cycles(self) -> int:
        """No bus stall: 0."""
        return 0


class EmuCan(_Registers):
    """EMUCAN at ``CAN_BASE`` (see module docstring)."""

    name = "EMUCAN"
    base = CAN_BASE

    def __init__(self) -> None:
        self.rx: deque[CanFrame] = deque()
        self.rx_overrun = 0
        self.tx: list[CanFrame] = []
        self._tx_regs = [0, 0, 0, 0]  # id, dlc, data0, data1

    def push(self, frame: CanFrame) -> bool:
        """Put ``frame`` into the RX FIFO; False (and counted in RX_OVERRUN) when the FIFO is full."""
        if len(self.rx) >= RX_FIFO_DEPTH:
            self.rx_overrun += 1
            return False
        if len(frame.data) > 8:
            raise ValueError(f"CAN frame data is {len(frame.data)} bytes; allowed 0..8")
        self.rx.append(frame)
        return True

    def take_tx(self) -> list[CanFrame]:
        """The frames the image sent since the last call, in order."""
        frames, self.tx = self.tx, []
        return frames

    def read(self, offset: int, size: int) -> int:
        """RX_COUNT, the head frame's RX_ID / RX_DLC / RX_DATA0..1, RX_OVERRUN, TX_FREE; others 0."""
        if offset == 0x00:
            return len(self.rx)
        if offset == 0x18:
            return self.rx_overrun & _MASK32
        if offset == 0x34:
            return TX_MAILBOXES
        if not self.rx or offset not in (0x04, 0x08, 0x0C, 0x10):
            return 0
        head = self.rx[0]
        if offset == 0x04:
            return head.can_id | (EXTENDED_ID if head.extended else 0)
        if offset == 0x08:
            return len(head.data)
        padded = head.data.ljust(8, b"\0")
        return int.from_bytes(padded[0:4] if offset == 0x0C else padded[4:8], "little")

    def write(self, offset: int, size: int, value: int) -> None:
        """RX_POP drops the head frame; TX_ID..TX_DATA1 latch; TX_SEND sends the latched frame."""
        if offset == 0x14 and value & 1 and self.rx:
            self.rx.popleft()
        elif offset in (0x20, 0x24, 0x28, 0x2C):
            self._tx_regs[(offset - 0x20) // 4] = value & _MASK32
        elif offset == 0x30 and value & 1:
            can_id, dlc, lo, hi = self._tx_regs
            data = (lo.to_bytes(4, "little") + hi.to_bytes(4, "little"))[:min(dlc, 8)]
            extended = bool(can_id & EXTENDED_ID)
            self.tx.append(CanFrame(can_id & (0x1FFF_FFFF if extended else 0x7FF), extended, data))


class Timebase(_Registers):
    """TIMEBASE at ``TIMEBASE_BASE``: NOW_US (offset 0), the runner's ``now_us`` modulo 2^32."""

    name = "TIMEBASE"
    base = TIMEBASE_BASE

    def __init__(self) -> None:
        self.now_us = 0

    def read(self, offset: int, size: int) -> int:
        """NOW_US at offset 0; other offsets 0."""
        return self.now_us & _MASK32 if offset == 0 else 0

    def write(self, offset: int, size: int, value: int) -> None:
        """Read-only: writes are ignored."""


class NvmController(_Registers):
    """The flash controller of the NVM page (see module docstring); ``attach`` before the image runs."""

    name = "NVM"
    base = NVM_CTRL_BASE

    def __init__(self) -> None:
        self.erases = 0
        self.programs = 0
        self.refused = 0  # writes while locked, outside the page, misaligned or over programmed bytes
        self._unlock_step = 0
        self._addr = 0
        self._lo = 0
        self._read: Callable[[int, int], bytes] | None = None
        self._write: Callable[[int, bytes], None] | None = None

    def attach(self, read: Callable[[int, int], bytes], write: Callable[[int, bytes], None]) -> None:
        """The emulated memory: ``read(addr, size)`` and ``write(addr, data)``."""
        self._read, self._write = read, write

    @property
    def unlocked(self) -> bool:
        """True after the two unlock keys in order."""
        return self._unlock_step == 2

    def page(self) -> bytes:
        """The page's 2 KiB as the image sees them."""
        return self._read(NVM_PAGE, NVM_PAGE_BYTES)

    def load(self, path: Path) -> None:
        """Put the page persisted in ``path`` into flash (a missing file: the page stays erased, 0xFF)."""
        data = path.read_bytes() if path.exists() else b"\xFF" * NVM_PAGE_BYTES
        if len(data) != NVM_PAGE_BYTES:
            raise ValueError(f"{path}: NVM page file is {len(data)} bytes; expected {NVM_PAGE_BYTES}")
        self._write(NVM_PAGE, data)

    def save(self, path: Path) -> None:
        """Persist the page to ``path`` (a power cycle: a new runner loads it)."""
        path.write_bytes(self.page())

    def read(self, offset: int, size: int) -> int:
        """Write-only registers: 0 (bit 0 of offset 0x00 reads 1 while unlocked)."""
        return int(self.unlocked) if offset == 0 else 0

    def write(self, offset: int, size: int, value: int) -> None:
        """UNLOCK keys, ERASE, ADDR, DATA_LO, DATA_HI (programs the double-word)."""
        if offset == 0x00:
            if value == NVM_KEYS[0]:
                self._unlock_step = 1  # the sequence starts over at the first key
            else:
                self._unlock_step = 2 if self._unlock_step == 1 and value == NVM_KEYS[1] else 0
        elif not self.unlocked:
            self.refused += 1
        elif offset == 0x04 and value & 1:
            self._write(NVM_PAGE, b"\xFF" * NVM_PAGE_BYTES)
            self.erases += 1
        elif offset == 0x08:
            self._addr = value & _MASK32
        elif offset == 0x0C:
            self._lo = value & _MASK32
        elif offset == 0x10:
            self._program(self._addr, self._lo | (value & _MASK32) << 32)

    def _program(self, addr: int, value: int) -> None:
        if not (NVM_PAGE <= addr <= NVM_PAGE + NVM_PAGE_BYTES - 8) or addr % 8:
            self.refused += 1
            return
        if self._read(addr, 8) != b"\xFF" * 8:
            self.refused += 1  # flash programs only erased double-words
            return
        self._write(addr, value.to_bytes(8, "little"))
        self.programs += 1


class Encoder(_Registers):
    """ENCODER at ``ENCODER_BASE`` (on-drive board): CNT, the signed hub encoder count (``count``)."""

    name = "ENCODER"
    base = ENCODER_BASE

    def __init__(self) -> None:
        self.count = 0

    def read(self, offset: int, size: int) -> int:
        """CNT at offset 0 (two's complement); others 0."""
        return self.count & _MASK32 if offset == 0 else 0

    def write(self, offset: int, size: int, value: int) -> None:
        """Read-only: writes are ignored."""


class Adc(_Registers):
    """ADC at ``ADC_BASE`` (on-drive board): ``strain_adc`` (4 signed 16-bit readings), ``ready``, and
    ``torque_q15``, the last TORQUE_Q15 the image wrote (None before the first)."""

    name = "ADC"
    base = ADC_BASE

    def __init__(self) -> None:
        self.strain_adc = [0] * ADC_CHANNELS
        self.ready = False
        self.torque_q15: int | None = None
        self.torque_writes = 0

    def read(self, offset: int, size: int) -> int:
        """DATA[0..3] sign-extended, READY; others 0."""
        if offset < 4 * ADC_CHANNELS and offset % 4 == 0:
            return self.strain_adc[offset // 4] & _MASK32
        return int(self.ready) if offset == 0x10 else 0

    def write(self, offset: int, size: int, value: int) -> None:
        """TORQUE_Q15 (offset 0x20): the low 16 bits as a signed Q15."""
        if offset == 0x20:
            low = value & 0xFFFF
            self.torque_q15 = low - 0x10000 if low & 0x8000 else low
            self.torque_writes += 1


@dataclass
class Board:
    """The peripherals of one board: ``hil`` (EMUCAN, TIMEBASE, NVM) or ``drive`` (+ ENCODER, ADC)."""

    name: str
    can: EmuCan
    timebase: Timebase
    nvm: NvmController
    encoder: Encoder | None = None
    adc: Adc | None = None

    def peripherals(self) -> list:
        """Every peripheral to map."""
        return [p for p in (self.can, self.timebase, self.nvm, self.encoder, self.adc) if p is not None]


BOARDS = ("hil", "drive")


def make_board(name: str) -> Board:
    """A fresh board ``name`` (one of ``BOARDS``)."""
    if name not in BOARDS:
        raise ValueError(f"board = {name!r} is not allowed; choose one of {', '.join(BOARDS)}")
    drive = name == "drive"
    return Board(name, EmuCan(), Timebase(), NvmController(), Encoder() if drive else None, Adc() if drive else None)
