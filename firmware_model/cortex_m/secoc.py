"""SecOC (``flexlink_secoc.c``) in the emulator image: the MAC and the verify, profiled and checked against Python.

``EmulatedSecoc`` drives the harness objects: ``init`` writes the raw key and calls
``flexctl_emu_secoc_init`` (``flexlink_secoc_init``, freshness cleared); ``mac`` and ``verify`` call
``flexlink_secoc_mac`` / ``flexlink_secoc_verify`` directly (arguments 5.. on the stack),
profiled like the step. ``profile_secoc`` runs them on ``SecocVector`` s (the caller's golden
frames with their Python MACs) and fails unless every emulated MAC equals the Python one.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from firmware_model.config import ControllerConfig
from firmware_model.cortex_m.controller import CortexMController
from firmware_model.cortex_m.emulator import CortexM
from firmware_model.cortex_m.image import build_elf
from firmware_model.cortex_m.profile import Profile

KEY_BYTES = 16
FRAME_BYTES = 8


@dataclass(frozen=True)
class SecocVector:
    """One authenticated message as the Python sender (``hil.can.secoc``) produced it."""

    data_id: int   # CAN id of the secured frame
    frames: bytes  # the secured frame(s), 8 bytes each
    fv: int        # the 64-bit freshness value
    mac: int       # the 32-bit truncated AES-CMAC Python computed


class EmulatedSecoc:
    """The SecOC functions of the harness image in ``machine`` (see module docstring)."""

    def __init__(self, machine: CortexM) -> None:
        self.machine = machine

    def init(self, raw_key: bytes) -> None:
        """Expand the 16-byte AES-128 key (``flexlink_secoc_init``) and clear the freshness state."""
        if len(raw_key) != KEY_BYTES:
            raise ValueError("the key is 16 bytes")
        self.machine.write(self.machine.address("flexctl_emu_secoc_raw"), raw_key)
        self.machine.call("flexctl_emu_secoc_init")

    def _frames(self, frames: bytes) -> int:
        if len(frames) not in (FRAME_BYTES, 2 * FRAME_BYTES):
            raise ValueError("one or two 8-byte frames")
        self.machine.write(self.machine.address("flexctl_emu_secoc_frames"), frames)
        return len(frames) // FRAME_BYTES

    def mac(self, data_id: int, frames: bytes, fv: int) -> int:
        """``flexlink_secoc_mac``: the 32-bit truncated CMAC of ``frames`` (8 or 16 bytes) under CAN id
        ``data_id`` and freshness value ``fv`` (profiled while a profile is on)."""
        m = self.machine
        n = self._frames(frames)
        # uint64 fv: the 5th argument, 8-byte aligned on the stack (low word first)
        m.profiled_call("flexlink_secoc_mac", m.address("flexctl_emu_secoc_key"), data_id, m.address("flexctl_emu_secoc_frames"), n,
                        fv & 0xFFFFFFFF, fv >> 32)
        return m.r0()

    def verify(self, data_id: int, frames: bytes, lsb: int, mac: int) -> bool:
        """``flexlink_secoc_verify`` as the controller runs it on each authenticated sample: the FV
        rebuilt from its 16 ``lsb``, the MAC checked, the freshness state moved on success
        (profiled while a profile is on)."""
        m = self.machine
        n = self._frames(frames)
        m.profiled_call("flexlink_secoc_verify", m.address("flexctl_emu_secoc_key"), m.address("flexctl_emu_secoc_freshness"), data_id,
                        m.address("flexctl_emu_secoc_frames"), n, lsb, mac)
        return m.r0() == 1


def profile_secoc(config: ControllerConfig, cpu: str, raw_key: bytes, vectors: Iterable[SecocVector],
                  build_root: str | Path | None = None,
                  extra_cflags: Iterable[str] = ()) -> tuple[Profile, Profile, EmulatedSecoc]:
    """Profile ``flexlink_secoc_verify`` on ``vectors`` in order (FVs rising, as a receiver sees them),
    then ``flexlink_secoc_mac`` on each; returns (verify, mac) profiles. Raises unless every emulated
    MAC equals the vector's, every verify accepts and the same frames with a flipped MAC bit are refused."""
    vectors = list(vectors)
    machine = CortexMController(config, cpu, elf=build_elf(config, cpu, build_root, extra_cflags)).machine
    secoc = EmulatedSecoc(machine)
    secoc.init(raw_key)
    machine.start_profile()
    for k, v in enumerate(vectors):
        if not secoc.verify(v.data_id, v.frames, v.fv & 0xFFFF, v.mac):
            raise RuntimeError(f"{cpu}: flexlink_secoc_verify refused vector {k} (FV {v.fv})")
    verify = machine.stop_profile()
    for k, v in enumerate(vectors):
        if secoc.verify(v.data_id, v.frames, (v.fv + 1) & 0xFFFF, v.mac ^ 1):
            raise RuntimeError(f"{cpu}: flexlink_secoc_verify accepted a flipped MAC bit (vector {k})")
    machine.start_profile()
    for k, v in enumerate(vectors):
        mac = secoc.mac(v.data_id, v.frames, v.fv)
        if mac != v.mac:
            raise RuntimeError(f"{cpu}: flexlink_secoc_mac of vector {k} is 0x{mac:08X}, Python 0x{v.mac:08X}")
    return verify, machine.stop_profile(), secoc
