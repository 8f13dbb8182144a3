"""The CiA 402 power state machine: statuswords read back, transitions, the master's way to OPERATION ENABLED."""

from __future__ import annotations

import pytest

from hil.nodes.drives import cia402_states as states

ALL = (states.SWITCH_ON_DISABLED, states.READY_TO_SWITCH_ON, states.SWITCHED_ON, states.OPERATION_ENABLED,
       states.QUICK_STOP_ACTIVE, states.FAULT)


@pytest.mark.parametrize("state", ALL)
def test_every_state_reads_back_from_its_statusword(state: str) -> None:
    assert states.state_of(states.statusword(state)) == state


def test_not_ready_to_switch_on_is_no_state() -> None:
    assert states.state_of(0x0000) is None


def test_the_master_walks_every_state_to_operation_enabled() -> None:
    state, controlword, walked = states.FAULT, 0, []
    while (command := states.command_towards_operation(state)) is not None:
        state, controlword = states.next_state(state, command, controlword), command
        walked.append(state)
        assert len(walked) <= len(ALL)
    assert walked == [states.SWITCH_ON_DISABLED, states.READY_TO_SWITCH_ON, states.SWITCHED_ON,
                      states.OPERATION_ENABLED]


def test_fault_reset_needs_a_rising_edge() -> None:
    assert states.next_state(states.FAULT, states.CW_FAULT_RESET, 0) == states.SWITCH_ON_DISABLED
    assert states.next_state(states.FAULT, states.CW_FAULT_RESET, states.CW_FAULT_RESET) == states.FAULT
