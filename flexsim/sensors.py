"""Sensor emulation: the hub encoder and the strain-gauge bridge with its amplifier and ADC.

Both return the raw integers a drive's peripherals deliver (``firmware_model.interface.Measurement``)
or ``None`` while a "dropout" fault is active (see ``flexsim.faults``: the caller then sends no
sample). Faults act on the output code after quantisation.

Strain-gauge defaults (``StrainGauge()``; ideal, noise-free):
quarter bridge, gauge factor 2.0, 5 V excitation -> 2.5 V per unit strain (2.5 mV at 1000
microstrain); amplifier gain 1000 -> 2500 V per unit strain; 16-bit bipolar ADC over +-2.5 V
(LSB 76.3 uV) -> 32.768 counts per microstrain, full scale +-1000 microstrain (+-32768 counts).
The Fig. 9 open-loop run (``flexsim.gauge``: 0.1 N*m for 0.1 s, the 0.4 m arm then turning at
0.5 rad/s) peaks at 245 / 251 / 464 / 238 microstrain at xi = 0.05 for 0.4 / 0.8 / 1.2 / 1.4 m,
i.e. 25-46 % of the range; beyond +-1000 microstrain the reading saturates at -32768 / +32767.
``StrainGauge.realistic()`` adds 1 uV rms input-referred noise (13 counts, 0.4 microstrain) and a
50 mV amplifier offset (655 counts).

Two errors a calibration does not see are off by default: a gain error (``gain_scale``, the real
chain's slope over the nominal ``counts_per_strain``: gauge-factor tolerance and amplifier gain
error together) and an offset that drifts linearly in time (``offset_drift_counts_s``, thermal
drift of the bridge and amplifier after the offset was taken at t = 0).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from flexsim.faults import Fault, SensorFaults
from flexsim.validate import check_integer, check_range

GAIN_SCALE_RANGE = (0.5, 2.0)
"""Allowed ``|StrainGauge.gain_scale|`` (real / nominal slope) [-]; negative: the bridge wired with reversed polarity."""

MAX_OFFSET_DRIFT_COUNTS_S = 1e3
"""Largest |offset drift| [counts/s] accepted."""


def _seeds(seed: int) -> tuple[np.random.SeedSequence, np.random.SeedSequence]:
    """Independent seed streams for the sensor's own noise and for its faults."""
    noise, faults = np.random.SeedSequence(seed).spawn(2)
    return noise, faults


class HubEncoder:
    """Incremental hub encoder after quadrature decoding: signed accumulated counts.

    Quantisation is ``floor(angle_rad * counts_per_rev / (2 pi))``: the count changes when the
    angle crosses a line, so -1e-9 rad reads -1 and +1e-9 rad reads 0 (a bias of -1/2 count,
    ``pi / counts_per_rev`` rad, on average). Zero angle reads 0 (the index at power-up).
    """

    def __init__(self, counts_per_rev: int = 16384, faults: Sequence[Fault] = (), seed: int = 0) -> None:
        check_integer("HubEncoder", "counts_per_rev", counts_per_rev, 4, 2**24)
        check_integer("HubEncoder", "seed", seed, 0, 2**63 - 1)
        self.counts_per_rev = counts_per_rev
        self._faults = SensorFaults(faults, _seeds(seed)[1])

    @property
    def rad_per_count(self) -> float:
        """Resolution [rad per count]."""
        return 2.0 * math.pi / self.counts_per_rev

    def read(self, angle_rad: float, time_s: float) -> int | None:
        """Counts for the hub angle ``angle_rad`` [rad] at ``time_s`` [s] (``None``: dropout)."""
        check_range("HubEncoder", "angle_rad", angle_rad, -1e6, 1e6)
        return self._faults.apply(math.floor(angle_rad / self.rad_per_count), time_s)


class StrainGauge:
    """Quarter-bridge strain gauge, instrumentation amplifier and bipolar ADC.

    Signal chain for a surface strain ``strain`` [-]:
    bridge output ``excitation_v * gauge_factor * strain / 4`` [V] (linearised quarter bridge; the
    exact bridge's ``1 / (1 + gauge_factor * strain / 2)`` factor is 0.1 % at 1000 microstrain and
    is left out so that ``counts_per_strain`` is exact), plus Gaussian noise ``noise_std_v`` [V rms]
    referred to the amplifier input; amplified by ``amplifier_gain`` and shifted by
    ``amplifier_offset_v`` [V, at the output]; converted by an ``adc_bits`` bipolar ADC with input
    range +-``adc_full_scale_v`` [V], rounding to the nearest code (mid-tread: zero volts reads 0)
    and saturating at ``-2**(bits-1)`` and ``2**(bits-1) - 1``.

    gain_scale: the real slope over the nominal one [-] (``counts_per_strain`` stays nominal, as a
    datasheet would give it; negative: a bridge wired with reversed polarity). offset_drift_counts_s: drift of the zero-strain reading [counts/s]
    from ``time_s = 0`` on (``offset_counts`` is the reading at t = 0).
    """

    def __init__(
        self,
        gauge_factor: float = 2.0,
        excitation_v: float = 5.0,
        amplifier_gain: float = 1000.0,
        amplifier_offset_v: float = 0.0,
        noise_std_v: float = 0.0,
        adc_bits: int = 16,
        adc_full_scale_v: float = 2.5,
        faults: Sequence[Fault] = (),
        seed: int = 0,
        gain_scale: float = 1.0,
        offset_drift_counts_s: float = 0.0,
    ) -> None:
        owner = "StrainGauge"
        check_range(owner, "gauge_factor", gauge_factor, 0.1, 200.0)
        check_range(owner, "excitation_v", excitation_v, 0.1, 30.0)
        check_range(owner, "amplifier_gain", amplifier_gain, 1.0, 1e5)
        check_range(owner, "adc_full_scale_v", adc_full_scale_v, 0.01, 100.0)
        check_range(owner, "amplifier_offset_v", amplifier_offset_v, -adc_full_scale_v, adc_full_scale_v)
        check_range(owner, "noise_std_v", noise_std_v, 0.0, 1.0)
        check_integer(owner, "adc_bits", adc_bits, 8, 24)
        check_integer(owner, "seed", seed, 0, 2**63 - 1)
        check_range(owner, "gain_scale", gain_scale, -GAIN_SCALE_RANGE[1], GAIN_SCALE_RANGE[1])
        if abs(gain_scale) < GAIN_SCALE_RANGE[0]:
            raise ValueError(f"{owner}.gain_scale = {gain_scale!r} is out of range; allowed {GAIN_SCALE_RANGE[0]} <= "
                             f"|gain_scale| <= {GAIN_SCALE_RANGE[1]} (negative: reversed polarity)")
        check_range(owner, "offset_drift_counts_s", offset_drift_counts_s, -MAX_OFFSET_DRIFT_COUNTS_S, MAX_OFFSET_DRIFT_COUNTS_S)
        self.gauge_factor = float(gauge_factor)
        self.excitation_v = float(excitation_v)
        self.amplifier_gain = float(amplifier_gain)
        self.amplifier_offset_v = float(amplifier_offset_v)
        self.noise_std_v = float(noise_std_v)
        self.adc_bits = adc_bits
        self.adc_full_scale_v = float(adc_full_scale_v)
        self.gain_scale = float(gain_scale)
        self.offset_drift_counts_s = float(offset_drift_counts_s)
        self._real_gain = self.amplifier_gain * self.gain_scale
        noise_seed, fault_seed = _seeds(seed)
        self._rng = np.random.default_rng(noise_seed)
        self._faults = SensorFaults(faults, fault_seed)

    @classmethod
    def realistic(
        cls, faults: Sequence[Fault] = (), seed: int = 0, gain_scale: float = 1.0, offset_drift_counts_s: float = 0.0
    ) -> StrainGauge:
        """The default chain with 1 uV rms input noise and a 50 mV amplifier offset (gain error and drift as given)."""
        return cls(
            noise_std_v=1e-6, amplifier_offset_v=0.05, faults=faults, seed=seed,
            gain_scale=gain_scale, offset_drift_counts_s=offset_drift_counts_s,
        )

    def set_gain_scale(self, gain_scale: float) -> None:
        """A new real / nominal slope [-] from now on (a plant change: ``flexsim.plant_change``); range as in ``__init__``."""
        check_range("StrainGauge", "gain_scale", gain_scale, -GAIN_SCALE_RANGE[1], GAIN_SCALE_RANGE[1])
        if abs(gain_scale) < GAIN_SCALE_RANGE[0]:
            raise ValueError(f"StrainGauge.gain_scale = {gain_scale!r} is out of range; allowed {GAIN_SCALE_RANGE[0]} "
                             f"<= |gain_scale| <= {GAIN_SCALE_RANGE[1]} (negative: reversed polarity)")
        self.gain_scale = float(gain_scale)
        self._real_gain = self.amplifier_gain * self.gain_scale

    @property
    def lsb_v(self) -> float:
        """ADC step [V]: ``2 * adc_full_scale_v / 2**adc_bits``."""
        return 2.0 * self.adc_full_scale_v / 2**self.adc_bits

    @property
    def code_min(self) -> int:
        """Lowest ADC code (negative saturation)."""
        return -(2 ** (self.adc_bits - 1))

    @property
    def code_max(self) -> int:
        """Highest ADC code (positive saturation)."""
        return 2 ** (self.adc_bits - 1) - 1

    @property
    def counts_per_strain(self) -> float:
        """ADC counts per unit strain (noise- and offset-free slope)."""
        return self.excitation_v * self.gauge_factor / 4.0 * self.amplifier_gain / self.lsb_v

    @property
    def offset_counts(self) -> int:
        """The noise-free reading at zero strain (the controller's ``strain_offset_counts``)."""
        return self._quantise(self.amplifier_offset_v)

    def _quantise(self, output_v: float) -> int:
        """Nearest ADC code for the amplifier output ``output_v`` [V], saturated to the code range."""
        return min(max(math.floor(output_v / self.lsb_v + 0.5), self.code_min), self.code_max)

    def draw_noise_v(self, count: int) -> np.ndarray:
        """The input-referred noise [V] that the next ``count`` calls of ``read`` would add, drawn now from
        the gauge's own stream (zeros for a noise-free gauge, which draws nothing).

        A batched simulator reads many gauges with one array operation and takes their noise from here:
        the draws are the very ones ``read`` would make, in the same order (``read`` must not be called
        on the same gauge as well, or the stream is consumed twice).
        """
        check_integer("StrainGauge", "count", count, 0, 2**31)
        if self.noise_std_v > 0.0:
            return self._rng.normal(0.0, self.noise_std_v, size=count)
        return np.zeros(count)

    def read(self, strain: float, time_s: float) -> int | None:
        """Signed ADC counts for surface strain ``strain`` [-] at ``time_s`` [s] (``None``: dropout)."""
        check_range("StrainGauge", "strain", strain, -1.0, 1.0)
        bridge_v = self.excitation_v * self.gauge_factor * strain / 4.0
        if self.noise_std_v > 0.0:
            bridge_v += float(self._rng.normal(0.0, self.noise_std_v))
        output_v = self._real_gain * bridge_v + self.amplifier_offset_v + self.offset_drift_counts_s * time_s * self.lsb_v
        code = self._faults.apply(self._quantise(output_v), time_s)
        return None if code is None else min(max(code, self.code_min), self.code_max)
