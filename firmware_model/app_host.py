"""The C controller node (``firmware_model/c/flexlink_app.c``) on the host-test board, driven through ctypes.

``build_app_host`` writes the bundle of a configuration (``c_bundle.write_generated`` with the DBC's CAN
code) and runs its Makefile's ``app-host`` target: ``build/libflexlink_app.so``, the application with
``board/board_host.c`` (host gcc; cached per sources, board layers, configuration and DBC). ``AppHost``
loads it and hands it frames and polls at the times the caller gives (microseconds); every call returns
the frames the application sent, as ``(arbitration id, 8 data bytes)`` in sending order. The library's
state is global: one ``AppHost`` per library path is live at a time (``AppHost(...)`` re-initialises it).

This module never imports ``hil``: the caller passes the DBC path (``hil.can.protocol.DBC_PATH``).
"""

from __future__ import annotations

import ctypes
import hashlib
import subprocess
from collections.abc import Sequence
from pathlib import Path

from firmware_model.build_cache import build_once, inputs_digest
from firmware_model.c_bundle import C_DIR, write_generated
from firmware_model.config import ControllerConfig

LIBRARY = "build/libflexlink_app.so"
KEY_BYTES = 16
FRAME_BYTES = 8
STATS_FIELDS = (
    "steps", "sensor_timeouts", "refused", "param_accepted", "param_refused", "mode_accepted", "mode_refused",
    "sent", "send_dropped", "received", "accepted", "foreign", "ignored", "wrong_length", "bad_crc", "repeated",
    "conflicting", "out_of_order", "lost", "authenticated", "unauthenticated", "orphaned", "unanswered",
    "incomplete_samples", "sensor_faults", "sensor_conflicts", "sensor_auth_failures", "resyncs",
    "param_not_derivable",
)
"""The uint32 fields of ``flexlink_app_stats_t`` (flexlink_app.h), in order; three uint8 and the trip follow."""
NVM_PAGE_BYTES = 2048

Frame = tuple[int, bytes]


class _Stats(ctypes.Structure):
    _fields_ = [*((name, ctypes.c_uint32) for name in STATS_FIELDS),
                ("key_provisioned", ctypes.c_uint8), ("state", ctypes.c_uint8), ("nvm_status", ctypes.c_uint8),
                ("trip", ctypes.c_uint32)]


def build_app_host(config: ControllerConfig, build_root: str | Path, dbc_path: str | Path, cc: str = "gcc",
                   encoder_zero_counts: int = 0) -> Path:
    """``libflexlink_app.so`` of ``config`` (built now unless cached under ``build_root``; ``encoder_zero_counts``: the
    calibration's encoder zero, ``flexctl_params.h``)."""
    dbc = Path(dbc_path)
    extra = (hashlib.sha256(dbc.read_bytes()).hexdigest(), cc, str(encoder_zero_counts))
    out = Path(build_root) / f"app-host-{inputs_digest(C_DIR, config, extra)}"

    def build(tmp: Path) -> None:
        write_generated(tmp, config, None, dbc, encoder_zero_counts)
        result = subprocess.run(["make", "-C", str(tmp), "-s", "app-host", f"CC={cc}"], capture_output=True, text=True)
        if result.returncode != 0:
            raise RuntimeError(f"make app-host failed in {tmp}:\n{result.stdout}\n{result.stderr}")

    return build_once(out, LIBRARY, build)


class AppHost:
    """The C node of one host library: ``frame`` / ``poll`` / ``local_sample`` return the frames it sent.

    key: the 16-byte SecOC key, or None for a blank key page (the node refuses to arm);
    sensor_timeout_us: the node's sensor timeout [us]; nvm_page: the 2 KiB image of the board's NVM page with
    the trip counter (``hil.can.freshness_store`` writes the same format), or None for a board without one
    (trip 0); ``nvm_image()`` reads it back.
    """

    def __init__(self, library: Path, key: bytes | None, sensor_timeout_us: int, nvm_page: bytes | None = None) -> None:
        lib = ctypes.CDLL(str(library))
        lib.flexlink_host_set_key.argtypes = [ctypes.c_char_p, ctypes.c_int]
        lib.flexlink_host_init.argtypes = [ctypes.c_uint32]
        lib.flexlink_host_frame.argtypes = [ctypes.c_uint32, ctypes.c_uint8, ctypes.c_char_p, ctypes.c_uint32]
        lib.flexlink_host_local_sample.argtypes = [ctypes.c_int32, ctypes.POINTER(ctypes.c_int16), ctypes.c_int,
                                                   ctypes.c_uint32]
        lib.flexlink_host_poll.argtypes = [ctypes.c_uint32]
        lib.flexlink_host_tx_count.restype = ctypes.c_uint32
        lib.flexlink_host_tx_get.argtypes = [ctypes.c_uint32, ctypes.c_char_p]
        lib.flexlink_host_tx_get.restype = ctypes.c_uint32
        lib.flexlink_host_torque_q15.restype = ctypes.c_int16
        if key is not None and len(key) != KEY_BYTES:
            raise ValueError(f"key has {len(key)} bytes; a SecOC key is {KEY_BYTES}")
        lib.flexlink_host_set_key(key if key is not None else b"\xff" * KEY_BYTES, int(key is not None))
        lib.flexlink_host_set_nvm.argtypes = [ctypes.c_void_p]
        if nvm_page is not None and len(nvm_page) != NVM_PAGE_BYTES:
            raise ValueError(f"nvm_page has {len(nvm_page)} bytes; the page is {NVM_PAGE_BYTES}")
        self._nvm = None if nvm_page is None else ctypes.create_string_buffer(bytes(nvm_page), NVM_PAGE_BYTES)
        lib.flexlink_host_set_nvm(None if self._nvm is None else ctypes.addressof(self._nvm))
        self._lib = lib
        self.init_result = lib.flexlink_host_init(sensor_timeout_us)

    def _sent(self) -> list[Frame]:
        lib = self._lib
        frames = []
        buf = ctypes.create_string_buffer(FRAME_BYTES)
        for i in range(lib.flexlink_host_tx_count()):
            frames.append((lib.flexlink_host_tx_get(i, buf), buf.raw))
        lib.flexlink_host_tx_clear()
        return frames

    def frame(self, arbitration_id: int, data: bytes, now_us: int) -> list[Frame]:
        """Hand one received frame (``len(data)`` is its DLC, 0..8) to the node at ``now_us``."""
        self._lib.flexlink_host_frame(arbitration_id, len(data), bytes(data).ljust(FRAME_BYTES, b"\0"), now_us)
        return self._sent()

    def local_sample(self, encoder_counts: int, strain_adc: Sequence[int], fresh: bool, now_us: int) -> list[Frame]:
        """The on-drive board's sample of one period (encoder counts, up to 4 strain readings)."""
        adc = (ctypes.c_int16 * 4)(*strain_adc)
        self._lib.flexlink_host_local_sample(encoder_counts, adc, int(fresh), now_us)
        return self._sent()

    def poll(self, now_us: int) -> list[Frame]:
        """The periodic work at ``now_us``."""
        self._lib.flexlink_host_poll(now_us)
        return self._sent()

    def poll_due(self) -> bool:
        """False while the SecOcAuth of the last answered sample is still due."""
        return bool(self._lib.flexlink_host_poll_due())

    @property
    def torque_q15(self) -> int:
        """The last torque the node gave the current loop (Q15)."""
        return int(self._lib.flexlink_host_torque_q15())

    def nvm_image(self) -> bytes | None:
        """The NVM page as the node left it (None: no page)."""
        return None if self._nvm is None else self._nvm.raw

    def stats(self) -> dict[str, int]:
        """``flexlink_app_stats`` by field name."""
        s = _Stats.in_dll(self._lib, "flexlink_app_stats")
        return {name: int(getattr(s, name)) for name, _ in _Stats._fields_}
