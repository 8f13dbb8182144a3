"""The C firmware as a ``Controller``: ``firmware_model/c/`` built for the host, driven by ctypes.

``CController`` behaves exactly like ``FixedController`` (same methods, same ``telemetry()``
keys, bit-identical outputs): every call goes to the C in ``libflexctl.so``, built by
``c_bundle.build_host`` for the configuration (cached per sources, config and flags in
``$FLEXLINK_C_BUILD`` or ``<tmp>/flexlink-c``). Float weights are quantised by the Python
model (one rounding rule) and handed to C as integer masters.
"""

from __future__ import annotations

import ctypes
import math
import os
import tempfile
from itertools import repeat
from pathlib import Path

import numpy as np

from firmware_model.config import ControllerConfig
from firmware_model.c_bundle import HOST_LIBRARY, build_host
from firmware_model.c_contract import RUNTIME_GAINS, STATUS_FIELDS, FixedGainC, gains_ctypes, status_ctypes, telemetry
from firmware_model.c_params import master_weights_qm, params_crc32
from firmware_model.fixed import FixedGain, to_float
from firmware_model.fixed_controller import COLUMNS, FixedController, FixedParams, check_int
from firmware_model.interface import Command, ControllerState, Measurement
from firmware_model.weights import Weights

MAX_GAUGES = 4
_SIZEOF = {"state": 0, "weights": 1, "measurement": 2, "command": 3, "status": 4, "gains": 5}
ERR_STATE = -3
"""``FLEXCTL_ERR_STATE``: the command is not allowed in the controller's state."""


def default_build_root() -> Path:
    """Where host builds are cached: ``$FLEXLINK_C_BUILD`` or ``<tmp>/flexlink-c``."""
    return Path(os.environ.get("FLEXLINK_C_BUILD", Path(tempfile.gettempdir()) / "flexlink-c"))


def host_library(config: ControllerConfig, extra_cflags: str = "") -> Path:
    """The path of ``libflexctl.so`` built for ``config`` (built now unless cached)."""
    return build_host(config, default_build_root(), extra_cflags) / "build" / HOST_LIBRARY


class _Measurement(ctypes.Structure):
    _fields_ = [
        ("encoder_counts", ctypes.c_int32),
        ("setpoint_counts", ctypes.c_int32),
        ("tip_truth_counts", ctypes.c_int32),
        ("strain_adc", ctypes.c_int16 * MAX_GAUGES),
    ]


class _Command(ctypes.Structure):
    _fields_ = [("torque_q15", ctypes.c_int16), ("state", ctypes.c_uint8)]


_Status = status_ctypes()
_Gains = gains_ctypes()


def _weights_type(max_hidden: int) -> type[ctypes.Structure]:
    class _Weights(ctypes.Structure):
        _fields_ = [
            ("hidden_qm", ctypes.c_int64 * (max_hidden * COLUMNS)),
            ("output_qm", ctypes.c_int64 * (max_hidden + 1)),
        ]

    return _Weights


class CController:
    """The C controller behind the ``Controller`` protocol (see module docstring).

    library_path: a ``libflexctl.so`` built by ``c_bundle.build_host`` for this ``config``
    (None: build or reuse one).
    """

    def __init__(self, config: ControllerConfig, weights: Weights | None = None, library_path: str | Path | None = None) -> None:
        self.config = config
        self.params = FixedParams.from_config(config)
        self.library_path = Path(library_path) if library_path is not None else host_library(config)
        lib = ctypes.CDLL(str(self.library_path))
        self._lib = lib
        lib.flexctl_host_params_crc32.restype = ctypes.c_uint32
        built, expected = lib.flexctl_host_params_crc32(), params_crc32(config)
        if built != expected:
            raise ValueError(
                f"{self.library_path} was built for another configuration: its parameters CRC-32 is 0x{built:08X}, "
                f"this config's is 0x{expected:08X} (build it with c_bundle.build_host for this config)"
            )
        max_hidden = lib.flexctl_host_max_hidden()
        if max_hidden < config.hidden_units:
            raise ValueError(f"{self.library_path} has storage for {max_hidden} hidden units; config.hidden_units = {config.hidden_units}")
        self._weights_t = _weights_type(max_hidden)
        sizes = {"weights": self._weights_t, "measurement": _Measurement, "command": _Command, "status": _Status,
                 "gains": _Gains}
        for name, ctype in sizes.items():
            if lib.flexctl_host_sizeof(_SIZEOF[name]) != ctypes.sizeof(ctype):
                raise RuntimeError(f"{self.library_path}: struct {name} layout differs from c_controller.py")
        words = (lib.flexctl_host_sizeof(_SIZEOF["state"]) + 7) // 8
        self._state = (ctypes.c_uint64 * words)()  # 8-byte aligned storage for flexctl_t
        self._m = _Measurement()
        self._c = _Command()
        self._s = _Status()
        self._saved = self._weights_t()  # what telemetry() reads the weights into
        if lib.flexctl_host_init(self._state) != 0:
            raise RuntimeError(f"flexctl_init failed in {self.library_path}")
        reference = FixedController(config).weight_crc32
        if self.telemetry()["weight_crc32"] != reference:
            raise ValueError(f"{self.library_path} was built for another configuration (initial weight CRC differs)")
        self._initial = self._weights_struct(*master_weights_qm(config, weights))
        if weights is not None and lib.flexctl_host_init_weights(self._state, ctypes.byref(self._initial)) != 0:
            raise ValueError("master weights outside the forward range")

    # -- weights ----------------------------------------------------------------------------
    def _weights_struct(self, hidden: list[int], output: list[int]) -> ctypes.Structure:
        w = self._weights_t()
        for k, v in enumerate(hidden):
            w.hidden_qm[k] = v
        for k, v in enumerate(output):
            w.output_qm[k] = v
        return w

    def _restore(self, w: ctypes.Structure) -> None:
        if self._lib.flexctl_restore_weights(self._state, ctypes.byref(w)) != 0:
            raise ValueError("master weights outside the forward range")

    def set_weights(self, weights: Weights) -> None:
        """Quantise float ``weights`` (as the Python model does) and load them into the C."""
        if weights.hidden_units != self.params.hidden_units:
            raise ValueError(f"weights have {weights.hidden_units} hidden units; config.hidden_units = {self.params.hidden_units}")
        self._restore(self._weights_struct(*master_weights_qm(self.config, weights)))

    def restore_initial_weights(self) -> None:
        """Load the weights this controller was built with (``flexctl_restore_weights``)."""
        self._restore(self._initial)

    def master_weights(self) -> tuple[list[int], list[int]]:
        """The C master weights (Q.M): hidden row-major ``[j * 10 + i]`` and output, biases last."""
        w = self._weights_t()
        self._lib.flexctl_save_weights(self._state, ctypes.byref(w))
        h = self.params.hidden_units
        return list(w.hidden_qm[: h * COLUMNS]), list(w.output_qm[: h + 1])

    def corrupt_weight(self) -> None:
        """Test hook: flip bit 0 of master hidden weight 0 (the next step faults; again repairs)."""
        self._lib.flexctl_host_corrupt_weight(self._state)

    def corrupt_snapshot(self) -> None:
        """Test hook: flip bit 0 of the supervisor's snapshot of master hidden weight 0 (its CRC mismatches)."""
        self._lib.flexctl_host_corrupt_snapshot(self._state)

    @property
    def weights(self) -> Weights:
        """The master weights as float ``Weights``."""
        m = self.params.master_frac_bits
        hidden, output = self.master_weights()
        rows = [[to_float(v, m) for v in hidden[j * COLUMNS : (j + 1) * COLUMNS]] for j in range(self.params.hidden_units)]
        return Weights(rows, [to_float(v, m) for v in output])

    @property
    def weight_crc32(self) -> int:
        """The stored CRC-32 of the weights."""
        self._lib.flexctl_get_status(self._state, ctypes.byref(self._s))
        return self._s.weight_crc32

    # -- Controller protocol ----------------------------------------------------------------
    def step(self, measurement: Measurement) -> Command:
        """One control period in C (``flexctl_step``); the same input checks as ``FixedController``."""
        p = self.params
        adc = measurement.strain_adc
        if len(adc) != p.gauge_count:
            raise ValueError(f"Measurement.strain_adc has {len(adc)} readings; the configuration has {p.gauge_count} gauges")
        m = self._m
        check_int("Measurement.encoder_counts", measurement.encoder_counts, -(2**31), 2**31 - 1)
        check_int("Measurement.setpoint_counts", measurement.setpoint_counts, -(2**31), 2**31 - 1)
        for i, v in enumerate(adc):
            check_int("Measurement.strain_adc[i]", v, -(2**15), 2**15 - 1)
            m.strain_adc[i] = v
        truth = measurement.tip_truth_counts
        if p.tip_from_truth:
            if truth is None:
                raise ValueError("Measurement.tip_truth_counts is None; tip_source='truth' needs it")
            check_int("Measurement.tip_truth_counts", truth, -(2**31), 2**31 - 1)
        m.encoder_counts = measurement.encoder_counts
        m.setpoint_counts = measurement.setpoint_counts
        m.tip_truth_counts = truth if p.tip_from_truth else 0
        self._lib.flexctl_step(self._state, ctypes.byref(m), ctypes.byref(self._c))
        return Command(self._c.torque_q15, ControllerState(self._c.state))

    def enable(self) -> None:
        """READY -> RUN (arms READY first when still in INIT); a FAULT stays latched."""
        self._lib.flexctl_enable(self._state)

    def arm(self) -> None:
        """INIT -> READY."""
        self._lib.flexctl_arm(self._state)

    def disable(self) -> None:
        """RUN -> READY; the next step commands zero torque."""
        self._lib.flexctl_disable(self._state)

    def reset(self) -> None:
        """Clear a FAULT, the estimators and the previous-step memory; back to READY. Weights kept."""
        self._lib.flexctl_reset(self._state)

    def on_sensor_timeout(self) -> None:
        """Latch FAULT(SENSOR_TIMEOUT); the next step commands zero torque."""
        self._lib.flexctl_sensor_timeout(self._state)

    def set_learning(self, enabled: bool) -> None:
        """Freeze (False) or resume (True) online learning."""
        self._lib.flexctl_set_learning(self._state, int(bool(enabled)))

    def set_friction_compensation(self, enabled: bool) -> bool:
        """Switch the friction feed-forward on or off (``flexctl_set_friction``); False outside INIT/READY."""
        return self._lib.flexctl_set_friction(self._state, int(bool(enabled))) == 0

    def telemetry(self) -> dict[str, float | int]:
        """``FixedController.telemetry()``'s keys and values, read from the C status."""
        s = self._s
        self._lib.flexctl_get_status(self._state, ctypes.byref(s))
        return telemetry({f.name: getattr(s, f.name) for f in STATUS_FIELDS}, self._weight_norm())

    def _weight_norm(self) -> float:
        """The Euclidean norm of the forward weights (the masters rounded by ``master_shift``, Q.W as floats): the
        ``FixedController`` figure, the same floats squared and summed in the same order; the rounding and the
        conversions as array operations (exact: int64 shifts, int32-range values to float64)."""
        w, p = self._saved, self.params
        self._lib.flexctl_save_weights(self._state, ctypes.byref(w))
        h = p.hidden_units
        masters = np.concatenate((np.frombuffer(w.hidden_qm, np.int64, h * COLUMNS),
                                  np.frombuffer(w.output_qm, np.int64, h + 1)))
        shift = p.master_shift
        forward = masters if shift == 0 else (masters >> shift) + ((masters >> (shift - 1)) & 1)  # fixed.rshift_round
        values = (forward / 2.0**p.weight_frac_bits).tolist()  # fixed.to_float
        return math.sqrt(sum(map(pow, values, repeat(2))))

    # -- run-time parameters and weight reset ------------------------------------------------
    def set_parameter(self, name: str, value: float) -> bool:
        """``FixedController.set_parameter`` in C: the Python model derives the gains, C takes the integers.

        ``ValueError`` (first, in every state) for a bad name or value; False when
        ``flexctl_set_gains`` refuses the state (outside INIT/READY). Nothing changes then.
        """
        config = self.config.with_parameter(name, value)
        params = FixedParams.from_config(config)
        gains = _Gains(*(FixedGainC(*getattr(params, field)) for field in RUNTIME_GAINS))
        rc = self._lib.flexctl_set_gains(self._state, ctypes.byref(gains))
        if rc == ERR_STATE:
            return False
        if rc != 0:
            raise RuntimeError(f"flexctl_set_gains returned {rc} for {name} = {value!r}")
        self.config, self.params = config, params
        return True

    def gains(self) -> dict[str, FixedGain]:
        """The run-time gains the C uses now (``flexctl_get_gains``), by ``FixedParams`` field name."""
        gains = _Gains()
        self._lib.flexctl_get_gains(self._state, ctypes.byref(gains))
        return {field: FixedGain(getattr(gains, field).mant, getattr(gains, field).shift) for field in RUNTIME_GAINS}

    def reset_weights(self) -> bool:
        """Restore the weights of construction (``flexctl_reset_weights``); False in RUN."""
        rc = self._lib.flexctl_reset_weights(self._state)
        if rc not in (0, ERR_STATE):
            raise RuntimeError(f"flexctl_reset_weights returned {rc}")
        return rc == 0
