"""Weight integrity: the CRC-32 of the weight image detects corruption before a weight is used.

Scheme (docs/firmware-cost.md "Weight integrity"): the image is the forward weights (int32) then the
masters (int64), 1,068 bytes for H = 8; its CRC-32 (telemetry) is kept as two CRC registers, the
forward part's and the masters'. Before a weight is used, every step checks what it uses: a
learning step the masters' CRC and that each output forward weight is its master rounded (it
re-derives every forward weight from the masters), any other step the forward part's CRC; through
``flexctl_hal_crc32`` (software default or a CRC peripheral); the Python model checks the same
parts with zlib. Guarantee: every 1-, 2- and 3-bit error and every burst of up to 32 bits in a part
a step uses latches FAULT(WEIGHT_CHECKSUM) in that step, before the use (torque 0 from that step
on, no learning from it); a corrupted hidden forward weight that a learning step overwrites from
its master is never used; any other pattern escapes with probability 2^-32.
"""

from __future__ import annotations

import ctypes
import zlib
from pathlib import Path

import numpy as np
import pytest

from firmware_model.c_bundle import build_host
from firmware_model.c_golden import GoldenStep, apply_op, read_golden
from firmware_model.c_params import load_config_json
from firmware_model.config import ENVELOPE_OFF, ControllerConfig
from firmware_model.fixed import rshift_round
from firmware_model.fixed_controller import COLUMNS, FixedController
from firmware_model.interface import ControllerState, FaultCode, Measurement

CONFIG = ControllerConfig(**ENVELOPE_OFF)  # the drives below are random, unphysical inputs
H = CONFIG.hidden_units
IMAGE_WORDS = 3 * (H * COLUMNS + H + 1)  # int32 forward words + 2 x int64 master words
GOLDEN_DIR = Path(__file__).resolve().parents[1] / "golden"


def image_bytes(model: FixedController) -> bytes:
    model._checksum()
    return bytes(model._crc_bytes)


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    path = build_host(CONFIG, tmp_path_factory.mktemp("crc-host")) / "build" / "libflexctl.so"
    lib = ctypes.CDLL(str(path))
    lib.flexctl_hal_crc32.restype = ctypes.c_uint32
    lib.flexctl_hal_crc32.argtypes = [ctypes.c_uint32, ctypes.c_void_p, ctypes.c_uint32]
    return lib


def c_crc(lib, data: bytes) -> int:
    buf = (ctypes.c_uint32 * (len(data) // 4)).from_buffer_copy(data)
    return lib.flexctl_hal_crc32(0xFFFFFFFF, buf, len(data) // 4) ^ 0xFFFFFFFF


def flipped(data: bytes, bits: list[int]) -> bytes:
    b = bytearray(data)
    for bit in bits:
        b[bit // 8] ^= 1 << (bit % 8)
    return bytes(b)


def test_image_size_and_hook_equals_zlib(lib) -> None:
    image = image_bytes(FixedController(CONFIG))
    assert len(image) == 4 * IMAGE_WORDS == 1068
    assert c_crc(lib, image) == zlib.crc32(image) == FixedController(CONFIG).weight_crc32
    rng = np.random.default_rng(3)
    for n in (0, 1, 2, 3, 4, 5, 6, 7, 8, 64, 267):  # every remainder of the four-word loop
        data = rng.integers(0, 256, 4 * n, dtype=np.uint8).tobytes()
        assert c_crc(lib, data) == zlib.crc32(data)


def test_every_single_bit_error_detected(lib) -> None:
    image = image_bytes(FixedController(CONFIG))
    good = zlib.crc32(image)
    for bit in range(8 * len(image)):
        bad = flipped(image, [bit])
        assert zlib.crc32(bad) != good, bit
        if bit % 3 == 0:
            assert c_crc(lib, bad) != good, bit


def test_double_and_triple_bit_errors_detected(lib) -> None:
    image = image_bytes(FixedController(CONFIG))
    good = zlib.crc32(image)
    rng = np.random.default_rng(11)
    n = 8 * len(image)
    for k in range(6000):
        bits = [int(b) for b in rng.choice(n, 2 if k % 2 else 3, replace=False)]
        bad = flipped(image, bits)
        assert zlib.crc32(bad) != good, bits
        if k % 4 == 0:
            assert c_crc(lib, bad) != good, bits


def test_bursts_up_to_32_bits_detected(lib) -> None:
    """A burst of length L: first and last bit flipped, the L - 2 between at random."""
    image = image_bytes(FixedController(CONFIG))
    good = zlib.crc32(image)
    rng = np.random.default_rng(5)
    n = 8 * len(image)
    for length in range(2, 33):
        for start in range(0, n - length + 1, 3):
            inner = [start + 1 + i for i in range(length - 2) if rng.random() < 0.5]
            bad = flipped(image, [start, start + length - 1, *inner])
            assert zlib.crc32(bad) != good, (start, length)
            if start % 97 == 0:
                assert c_crc(lib, bad) != good, (start, length)


# -- through the controllers: detection latency ---------------------------------------------
def _drive(model, steps: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        model.step(Measurement(int(rng.integers(-2000, 2000)), (int(rng.integers(-500, 500)),), int(rng.integers(-500, 500))))


def _flip_python(model: FixedController, bit: int) -> None:
    """Flip image bit ``bit`` (zlib byte order) in the model's weight lists."""
    word, b = divmod(bit, 32)
    n32 = H * COLUMNS + H + 1
    if word < n32:
        arr, k, width = (model.w_hidden_qw, word, 32) if word < H * COLUMNS else (model.w_output_qw, word - H * COLUMNS, 32)
    else:
        m = word - n32
        k64, half = divmod(m, 2)
        arr, k, width = (model.m_hidden_qm, k64, 64) if k64 < H * COLUMNS else (model.m_output_qm, k64 - H * COLUMNS, 64)
        b += 32 * half
    v = (arr[k] & ((1 << width) - 1)) ^ (1 << b)
    arr[k] = v - (1 << width) if v >= 1 << (width - 1) else v


N_FORWARD = H * COLUMNS + H + 1  # int32 forward words, then 2 x N_FORWARD master words


def used_by_the_step(word: int, learns: bool) -> bool:
    """Whether a step reads image word ``word`` before overwriting it: a learning step the masters
    and the output forward weights, any other step the forward weights."""
    if learns:
        return word >= H * COLUMNS
    return word < N_FORWARD


def learns_next(model: FixedController) -> bool:
    """Whether the model's next step learns (RUN after a RUN step, learning on: the supervisor may
    have frozen it)."""
    return model.safety.state == ControllerState.RUN and bool(model.prev_ran) and bool(model.learning_enabled)


@pytest.mark.parametrize("learning", [True, False], ids=["learning", "frozen"])
def test_python_model_faults_before_a_corrupted_word_is_used(learning: bool) -> None:
    model = FixedController(CONFIG)
    model.set_learning(learning)
    model.enable()
    _drive(model, 3, 1)
    kinds = set()
    for word in range(IMAGE_WORDS):
        learning = learns_next(model)
        bits = [32 * word + (7 * word) % 32]
        if word % 5 == 0:
            bits.append(32 * word + (7 * word + 9) % 32)  # a double flip in the same word
        for bit in bits:
            _flip_python(model, bit)
        learn_steps = model.learn_steps
        m = Measurement(100, (10,), 50)
        cmd = model.step(m)
        if used_by_the_step(word, learning):
            assert cmd.state == ControllerState.FAULT and cmd.torque_q15 == 0, word
            assert model.safety.fault_code == FaultCode.WEIGHT_CHECKSUM
            assert model.learn_steps == learn_steps  # nothing learnt from a corrupt image
            for bit in bits:
                _flip_python(model, bit)
        elif learning:  # a hidden forward weight, re-derived from its intact master: healed, never used
            shift = model.params.master_shift
            assert cmd.state == ControllerState.RUN and model.learn_steps == learn_steps + 1, word
            assert model.w_hidden_qw == [rshift_round(v, shift) for v in model.m_hidden_qm], word
            assert model.weight_crc32 == model._checksum(), word  # the stored CRC is the image's again
        else:  # a master a frozen step does not read: caught by the first learning step, before its use
            assert cmd.state == ControllerState.RUN, word
            model.set_learning(True)
            assert model.step(m).state == ControllerState.FAULT, word
            assert model.learn_steps == learn_steps
            model.set_learning(False)  # as before this word (the supervisor's freeze, or the parameter)
            for bit in bits:
                _flip_python(model, bit)
        kinds.add((learning, used_by_the_step(word, learning)))
        model.reset()
        model.enable()
        _drive(model, 2, word)
        assert model.safety.state == ControllerState.RUN
    assert len(kinds) >= 2  # both outcomes were exercised


from firmware_model.cortex_m import CortexMController, arm_gcc_available  # noqa: E402


def _emulator(tmp_path_factory, hw_crc: bool, config: ControllerConfig = CONFIG):
    pytest.importorskip("unicorn", reason="unicorn not installed (pip install -e '.[test]')")
    if not arm_gcc_available():
        pytest.skip("arm-none-eabi-gcc not installed (apt-get update && apt-get install -y gcc-arm-none-eabi)")
    return CortexMController(config, "cortex-m4", build_root=tmp_path_factory.mktemp("crc-emu"), hw_crc=hw_crc)


def test_m4_software_crc_equals_zlib_for_every_run_length(tmp_path_factory) -> None:
    """The Cortex-M4 build's scheduled word loop (eight words per iteration, the (n - 1) mod 8 before them in runs of
    4, 2 and 1, the last word by the C step) equals zlib for every n = 0..17 (each combination of the runs, with and
    without a whole octet) and the image's part sizes (18, 89, 178, 267), called in the emulator."""
    c = _emulator(tmp_path_factory, False)
    m = c.machine
    buffer = m.address("flexctl_emu_weights")  # a harness buffer (int64 weights, >= 267 words)
    rng = np.random.default_rng(24)
    for n in (*range(18), 89, 178, 267):
        data = rng.integers(0, 256, 4 * n, dtype=np.uint8).tobytes()
        m.write(buffer, data)
        m.call("flexctl_hal_crc32", 0xFFFFFFFF, buffer, n)
        assert m.r0() ^ 0xFFFFFFFF == zlib.crc32(data), f"{n} words"


@pytest.mark.parametrize("hw_crc", [False, True], ids=["software", "crc-unit"])
def test_firmware_faults_like_the_model_for_every_word(tmp_path_factory, hw_crc: bool) -> None:
    """The Cortex-M4 build (emulated): a flip in any word, a double flip, a 32-bit burst."""
    c = _emulator(tmp_path_factory, hw_crc)
    py = FixedController(CONFIG)
    regions = c.weight_image_offsets()
    starts = [off for off, _ in regions]
    sizes = [size for _, size in regions]
    assert sum(sizes) == 4 * IMAGE_WORDS

    def c_offset(byte: int) -> int:
        for start, size in zip(starts, sizes):
            if byte < size:
                return start + byte
            byte -= size
        raise IndexError(byte)

    for model in (c, py):
        model.enable()
        _drive(model, 3, 1)
    for word in range(IMAGE_WORDS):
        if word % 7 == 3:
            bits = [32 * word + i for i in range(32) if i in (0, 31) or (word >> (i % 8)) & 1]  # 32-bit burst
        elif word % 5 == 0:
            bits = [32 * word + (7 * word) % 32, 32 * word + (7 * word + 9) % 32]
        else:
            bits = [32 * word + (7 * word) % 32]
        for bit in bits:
            c.flip_bit(c_offset(bit // 8), bit % 8)
            _flip_python(py, bit)
        m = Measurement(100 + word, (10,), 50)
        learns = learns_next(py)
        assert c.step(m) == py.step(m), word
        used = used_by_the_step(word, learns)
        assert (py.safety.state == ControllerState.FAULT) == used, word
        assert c.telemetry()["fault_code"] == (FaultCode.WEIGHT_CHECKSUM if used else FaultCode.NONE), word
        if not used:  # healed by the learning step: nothing left to repair
            bits = []
        for bit in bits:
            c.flip_bit(c_offset(bit // 8), bit % 8)
            _flip_python(py, bit)
        for model in (c, py):
            model.reset()
            model.enable()
        for k in range(2):
            m = Measurement(word * 3 + k, (k,), word)
            assert c.step(m) == py.step(m)
        assert c.weight_crc32 == py.weight_crc32
    assert c.master_weights() == (py.m_hidden_qm, py.m_output_qm)


def test_crc_unit_build_matches_golden(tmp_path_factory) -> None:
    """The CRC-peripheral flexctl_hal_crc32 gives every golden CRC (default case, 10,000 steps)."""
    c = _emulator(tmp_path_factory, True, load_config_json(GOLDEN_DIR / "default.json"))
    _, items = read_golden((GOLDEN_DIR / "default.golden").read_bytes())
    steps = [i for i in items if isinstance(i, GoldenStep)][:10_000]
    for k, item in enumerate(steps):
        apply_op(c, item.op)
        cmd = c.step(Measurement(item.encoder_counts, item.strain_adc, item.setpoint_counts))
        assert (cmd.torque_q15, int(cmd.state), c.weight_crc32) == (item.torque_q15, item.state, item.weight_crc32), k
    assert any(item.op == 8 for item in steps)  # a corruption was among them
