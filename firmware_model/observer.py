"""The full-state cost's state observer and cost terms, in float64 and in fixed point (docs/controller.md
"Full-state cost").

The observer runs on the state relative to the reference, ``z = x - r e_0`` (state 0 is the rigid
angle; the rest state at angle r is ``r e_0``, which the plant keeps without torque: ``A e_0 = e_0``,
``C e_0 = [1, 0, ...]``). Per step, with the desired angle's change ``dr`` since the last step, the
measurement ``y = [hub - desired [rad], strain_i [counts, offset removed]]`` and the learned torque
of the previous step ``tau_prev`` [N*m]:

    z <- z - dr e_0;   z <- F z + G tau_prev + L y,   F = (I - L C) A,  G = (I - L C) B

(the current-estimate observer ``z_k = (I - L C)(A z_{k-1} + B tau_{k-1}) + L y_k``). The first
sample after a reset starts from ``z = 0`` (no change of r). A sample on which any gauge reads at an end
of its ADC's range (``strain_at_rail``: the int16 code -32768 or 32767, the bridge beyond full scale) is
no measurement of the strain: it is corrected with the encoder alone, ``F_e = (I - l_e c_0) A``,
``G_e = (I - l_e c_0) B`` and ``l_e`` (``state_observer_l_encoder``, the encoder-only filter's gain;
``c_0`` the hub row of C) in place of F, G and L, the strains left out (``encoder_observer_matrices``).
``F``, ``G``, ``F_e`` and ``G_e`` are formed once from the configuration in float64
(``observer_matrices``): the fixed-point constants are quantised from them.

The cost is ``J = 0.5 (R tau_prev^2 + sum_i W_i z_i^2)``: ``dJ/dtau = R tau_prev + sum_i W_i b_i z'_i``
with the assumed plant gains ``b_i = dz_i/dtau`` (``state_observer_b``), where ``z' = z + dr e_0`` is the
estimate relative to the reference ``tau_prev`` was computed for (the previous step's): a change of the
reference is no consequence of the torque, so the learning signal of the sample at a reference step does not
carry the jump (``W_0 b_0 dr``, which would otherwise kick the network once per step).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from firmware_model.config import ControllerConfig
from firmware_model.fixed import INT16_MAX, INT16_MIN, FixedGain, SatCounter, add64_sat, make_gain, mul_gain, sat32

Q15_SHIFT = 15


def observer_matrices(config: ControllerConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(F, G, L) of the current-estimate observer in float64: F (n, n), G (n,), L (n, m)."""
    a = np.array(config.state_observer_a, dtype=float)
    b = np.array(config.state_observer_b, dtype=float)
    c = np.array(config.state_observer_c, dtype=float)
    gain = np.array(config.state_observer_l, dtype=float)
    correction = np.eye(a.shape[0]) - gain @ c
    return correction @ a, correction @ b, gain


def encoder_observer_matrices(config: ControllerConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(F_e, G_e, l_e) of the encoder-only correction (a gauge at its rail) in float64: F_e (n, n), G_e (n,),
    l_e (n,)."""
    a = np.array(config.state_observer_a, dtype=float)
    b = np.array(config.state_observer_b, dtype=float)
    hub_row = np.array(config.state_observer_c[0], dtype=float)
    gain = np.array(config.state_observer_l_encoder, dtype=float)
    correction = np.eye(a.shape[0]) - np.outer(gain, hub_row)
    return correction @ a, correction @ b, gain


def strain_at_rail(strain_adc: tuple[int, ...] | list[int]) -> bool:
    """True when any gauge's raw ADC code is at an end of the int16 range (no measurement of the strain)."""
    return any(code <= INT16_MIN or code >= INT16_MAX for code in strain_adc)


def state_gradient_gains(config: ControllerConfig) -> np.ndarray:
    """``W_i b_i`` per state: the factors of z_i in dJ/dtau [N*m per state unit times R's units]."""
    return np.array(config.state_weights) * np.array(config.state_observer_b)


def full_state_cost(config: ControllerConfig, z: np.ndarray) -> float:
    """The state terms ``0.5 sum_i W_i z_i^2`` of the full-state cost (units of J)."""
    return 0.5 * float(np.dot(np.array(config.state_weights), z * z))


def full_state_derivative(config: ControllerConfig, z: np.ndarray, tau_prev_nm: float, shift_rad: float = 0.0) -> float:
    """dJ/dtau_{k-1} of the full-state cost: ``R tau_prev + sum_i W_i b_i z_i + W_0 b_0 shift``, ``shift_rad``
    the reference change [rad] of this step (``StateObserver.shift_rad``: the estimate against the previous
    reference)."""
    gains = state_gradient_gains(config)
    return config.r * tau_prev_nm + float(np.dot(gains, z)) + float(gains[0]) * shift_rad


class StateObserver:
    """Float64 observer of the full-state cost. ``z`` (n,): the estimate after the last ``update``;
    ``shift_rad``: the reference change [rad] that update applied (0 on a first sample)."""

    __slots__ = ("f", "g", "l", "f_enc", "g_enc", "l_enc", "z", "shift_rad", "_desired_prev", "_first")

    def __init__(self, config: ControllerConfig) -> None:
        self.f, self.g, self.l = observer_matrices(config)
        self.f_enc, self.g_enc, self.l_enc = encoder_observer_matrices(config)
        self.z = np.zeros(self.f.shape[0])
        self.shift_rad = 0.0
        self._desired_prev = 0.0
        self._first = True

    def update(self, desired_rad: float, measured: np.ndarray, tau_prev_nm: float, rail: bool = False) -> np.ndarray:
        """One step on ``measured = [hub - desired, strains...]`` ([rad], [counts]); ``rail``: a gauge read at its
        rail (``strain_at_rail``), the encoder-only correction; returns ``z``."""
        if self._first:
            self._desired_prev, self._first = desired_rad, False
        self.shift_rad = desired_rad - self._desired_prev
        self.z[0] -= self.shift_rad
        self._desired_prev = desired_rad
        if rail:
            self.z = self.f_enc @ self.z + self.g_enc * tau_prev_nm + self.l_enc * measured[0]
        else:
            self.z = self.f @ self.z + self.g * tau_prev_nm + self.l @ measured
        return self.z

    def reset(self) -> None:
        """Back to z = 0; the next update is a first sample."""
        self.z[:] = 0.0
        self.shift_rad = 0.0
        self._first = True


STATE_LIMIT_LOG2 = 31
"""The fixed-point states are int32 Q.S (|z| < 2**(31 - S) in its units), saturated and counted."""


@dataclass(frozen=True)
class FixedObserverParams:
    """The observer's and cost's integer constants (``FixedGain``: ``y = rshift_round(x * mant, shift)``).

    f[i][j]: Q.S -> Q.S; g[i]: torque N*m Q.S -> Q.S; l_hub[i]: rad Q.S -> Q.S; l_strain[i][k]: counts
    -> Q.S; inputs[i]: Q.S -> Q15 (1 / state_scales[i]); half_w[i]: Q.S -> Q.S (0.5 W_i);
    grad[i]: Q.S -> Q.S (W_i b_i); f_enc, g_enc, l_enc: F_e, G_e, l_e of the encoder-only correction (as f, g,
    l_hub). State i in Q.S of its own unit.
    """

    f: tuple[tuple[FixedGain, ...], ...]
    g: tuple[FixedGain, ...]
    l_hub: tuple[FixedGain, ...]
    l_strain: tuple[tuple[FixedGain, ...], ...]
    inputs: tuple[FixedGain, ...]
    half_w: tuple[FixedGain, ...]
    grad: tuple[FixedGain, ...]
    f_enc: tuple[tuple[FixedGain, ...], ...]
    g_enc: tuple[FixedGain, ...]
    l_enc: tuple[FixedGain, ...]

    @classmethod
    def from_config(cls, config: ControllerConfig) -> FixedObserverParams:
        """Quantise ``observer_matrices`` and the weights; ``ValueError`` naming a constant that does not fit."""
        s = config.formats.signal_frac_bits
        f, g, gain = observer_matrices(config)
        f_enc, g_enc, l_enc = encoder_observer_matrices(config)
        n = f.shape[0]
        big = 2**31
        return cls(
            f=tuple(tuple(make_gain(float(f[i, j]), s, s, big, f"observer F[{i}][{j}]") for j in range(n)) for i in range(n)),
            g=tuple(make_gain(float(g[i]), s, s, big, f"observer G[{i}]") for i in range(n)),
            l_hub=tuple(make_gain(float(gain[i, 0]), s, s, big, f"state_observer_l[{i}][0]") for i in range(n)),
            l_strain=tuple(
                tuple(make_gain(float(gain[i, k]), 0, s, 2**17, f"state_observer_l[{i}][{k}]") for k in range(1, gain.shape[1]))
                for i in range(n)
            ),
            inputs=tuple(make_gain(1.0 / scale, s, Q15_SHIFT, big, f"1 / state_scales[{i}]") for i, scale in enumerate(config.state_scales)),
            half_w=tuple(make_gain(0.5 * w, s, s, big, f"0.5 state_weights[{i}]") for i, w in enumerate(config.state_weights)),
            grad=tuple(make_gain(float(v), s, s, big, f"state_weights[{i}] * state_observer_b[{i}]")
                       for i, v in enumerate(state_gradient_gains(config))),
            f_enc=tuple(tuple(make_gain(float(f_enc[i, j]), s, s, big, f"encoder-only observer F[{i}][{j}]") for j in range(n))
                        for i in range(n)),
            g_enc=tuple(make_gain(float(g_enc[i]), s, s, big, f"encoder-only observer G[{i}]") for i in range(n)),
            l_enc=tuple(make_gain(float(l_enc[i]), s, s, big, f"state_observer_l_encoder[{i}]") for i in range(n)),
        )


class FixedStateObserver:
    """The observer in integers (C: ``flexctl_state_*`` in flexctl.c). ``z_qs``: int32 Q.S per state;
    ``shift_qs``: the reference change [rad Q.S] the last ``update`` applied."""

    def __init__(self, params: FixedObserverParams) -> None:
        self.params = params
        n = len(params.g)
        self.z_qs = [0] * n
        self.shift_qs = 0
        self._next = [0] * n
        self.desired_prev_counts = 0
        self.first = 1

    def desired_delta(self, setpoint_counts: int) -> int:
        """Counts the desired angle moved since the last step (0 on a first sample); remembers this one."""
        delta = 0 if self.first else setpoint_counts - self.desired_prev_counts
        self.desired_prev_counts = setpoint_counts
        self.first = 0
        return delta

    def update(self, desired_delta_qs: int, hub_error_qs: int, strains: list[int], tau_prev_qs: int, sat: SatCounter,
               rail: bool = False) -> None:
        """``z_0 -= dr`` (saturated), then ``z_i = sat32(sum_j F_ij z_j + G_i tau + L_i0 y_hub + sum_k L_ik s_k)``,
        every product rounded on its own, summed in saturating int64 in that order; ``rail``: a gauge at its rail,
        ``F_e``, ``G_e``, ``l_e`` and no strain terms."""
        p = self.params
        z = self.z_qs
        self.shift_qs = desired_delta_qs
        z[0] = sat32(z[0] - desired_delta_qs, sat)
        nxt = self._next
        f, g, l_hub = (p.f_enc, p.g_enc, p.l_enc) if rail else (p.f, p.g, p.l_hub)
        for i, row in enumerate(f):
            acc = 0
            for j, gain in enumerate(row):
                acc = add64_sat(acc, mul_gain(z[j], gain), sat)
            acc = add64_sat(acc, mul_gain(tau_prev_qs, g[i]), sat)
            acc = add64_sat(acc, mul_gain(hub_error_qs, l_hub[i]), sat)
            if not rail:
                for k, gain in enumerate(p.l_strain[i]):
                    acc = add64_sat(acc, mul_gain(strains[k], gain), sat)
            nxt[i] = sat32(acc, sat)
        z[:] = nxt

    def reset(self) -> None:
        """Back to z = 0; the next update is a first sample."""
        self.z_qs[:] = [0] * len(self.z_qs)
        self.shift_qs = 0
        self.first = 1
