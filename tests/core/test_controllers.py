"""Which controller a node builds: the ``fixed`` controller's step (``fixed_step_kind``) and ``build_controller``."""

import pytest

from firmware_model.c_controller import CController
from firmware_model.fixed_controller import FixedController
from firmware_model.interface import Measurement
from hil.core import controllers
from hil.core.controllers import build_controller, fixed_step_kind
from hil.core.errors import ConfigError
from hil.core.settings import SimSettings, prepare


@pytest.fixture(scope="module")
def parts():
    return prepare(SimSettings())


def test_auto_is_the_compiled_c_in_lockstep_only_and_python_is_always_the_python_model(parts):
    assert fixed_step_kind("fixed", "lockstep", "auto", parts.config) == ("c", None)
    assert fixed_step_kind("fixed", "realtime", "auto", parts.config) == ("fixed", None)
    assert fixed_step_kind("fixed", "realtime", "c", parts.config) == ("c", None)
    assert fixed_step_kind("fixed", "lockstep", "python", parts.config) == ("fixed", None)
    for kind in ("float", "baseline", "c", "pil"):  # one step each: the option does not apply
        assert fixed_step_kind(kind, "lockstep", "auto", parts.config) == (kind, None)


def test_without_a_compiler_auto_falls_back_with_a_one_line_notice_and_a_forced_c_is_a_config_error(parts, monkeypatch):
    monkeypatch.setattr(controllers.shutil, "which", lambda tool: None if tool == "gcc" else "/usr/bin/" + tool)
    kind, notice = fixed_step_kind("fixed", "lockstep", "auto", parts.config)
    assert kind == "fixed" and "\n" not in notice and "gcc not found" in notice and "Python" in notice
    with pytest.raises(ConfigError, match="--fixed-step c: the C step cannot be built: gcc not found"):
        fixed_step_kind("fixed", "lockstep", "c", parts.config)
    with pytest.raises(ConfigError, match="--fixed-step 'fast' is not allowed; choose one of auto, c, python"):
        fixed_step_kind("fixed", "lockstep", "fast", parts.config)


def test_the_c_step_a_lockstep_node_builds_answers_as_the_python_model(parts):
    """The two steps of ``fixed`` (the node's choice only changes speed): 300 learning steps, torques equal."""
    kind, _ = fixed_step_kind("fixed", "lockstep", "auto", parts.config)
    c, python = build_controller(kind, parts.config, parts.plant), build_controller("fixed", parts.config, parts.plant)
    assert isinstance(c, CController) and isinstance(python, FixedController)
    for controller in (c, python):
        controller.enable()
    torques = {id(c): [], id(python): []}
    for k in range(300):
        m = Measurement(encoder_counts=(k * 37) % 900 - 450, setpoint_counts=2000 if k % 200 < 100 else -2000,
                        strain_adc=((k * 11) % 300 - 150,))
        for controller in (c, python):
            torques[id(controller)].append(controller.step(m).torque_q15)
    assert torques[id(c)] == torques[id(python)] and len(set(torques[id(c)])) > 10
    assert c.telemetry() == python.telemetry()
