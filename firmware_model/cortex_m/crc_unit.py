"""An STM32-style CRC unit as an emulated peripheral (the hardware ``flexctl_hal_crc32`` of the harness).

Register layout of the STM32 CRC unit at ``CRC_UNIT_BASE``: DR (offset 0x0) takes a 32-bit word
and reads the CRC register, CR (0x8) bit 0 RESET loads INIT (0x10). The unit is configured
zlib-compatible (REV_IN = word, REV_OUT), so the model keeps the reflected CRC register and
advances it with the reflected CRC-32 table of ``firmware_model.tables.Crc32`` (the same CRC
as the software path). Each word holds the bus ``CYCLES_PER_WORD`` cycles; the store to DR is
costed as one cycle by the timing model, the unit's wait is the rest.
"""

from __future__ import annotations

from firmware_model.tables import Crc32

CRC_UNIT_BASE = 0x4002_3000
CYCLES_PER_WORD = 4
"""STM32 CRC unit: one 32-bit word per 4 AHB cycles; a DR write waits for the previous word."""
HW_CRC_FLAGS = ("-DFLEXCTL_HAL_CRC32_EXTERNAL", "-DEMU_HW_CRC")
"""Build the harness's peripheral ``flexctl_hal_crc32`` instead of the software default."""

_DR = 0x0
_CR = 0x8
_INIT = 0x10


class CrcUnit:
    """The CRC unit's registers (a ``memory_map.Peripheral``)."""

    name = "CRC unit"
    base = CRC_UNIT_BASE
    size = 0x1000
    wait_function = "flexctl_hal_crc32"

    def __init__(self) -> None:
        self.init = 0xFFFF_FFFF
        self.crc = 0xFFFF_FFFF  # the reflected CRC register
        self.words = 0          # words fed since the last take_wait_cycles
        self._table = Crc32().table

    def read(self, offset: int, size: int) -> int:
        """DR: the CRC register; INIT: its reset value; other offsets read 0."""
        return self.crc if offset == _DR else self.init if offset == _INIT else 0

    def write(self, offset: int, size: int, value: int) -> None:
        """INIT: the reset value; CR bit 0: reset; DR: one word through the CRC (LSB first)."""
        if offset == _INIT:
            self.init = value
        elif offset == _CR and value & 1:
            self.crc = self.init
        elif offset == _DR:
            crc = self.crc ^ value
            for _ in range(4):
                crc = self._table[crc & 0xFF] ^ (crc >> 8)
            self.crc = crc
            self.words += 1

    def take_wait_cycles(self) -> int:
        """The bus cycles beyond the DR store's one since the last call: ``words * (CYCLES_PER_WORD - 1)``."""
        stall = self.words * (CYCLES_PER_WORD - 1)
        self.words = 0
        return stall
